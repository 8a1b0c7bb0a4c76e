//! SIGINT, SIGTERM, SIGHUP and SIGQUIT end a node cleanly (the motor bridge zeroes its motors on
//! the way out). SIGHUP matters on a robot: a bridge started by hand over SSH gets it when the
//! SSH session drops, and its default action would end the process with the motors running.

/// Resolves on the first stop signal, naming it (or Ctrl-C where there are no Unix signals).
pub async fn shutdown_signal() -> &'static str {
    #[cfg(unix)]
    {
        use tokio::signal::unix::{SignalKind, signal};
        let kinds = [
            (SignalKind::interrupt(), "SIGINT"),
            (SignalKind::terminate(), "SIGTERM"),
            (SignalKind::hangup(), "SIGHUP"),
            (SignalKind::quit(), "SIGQUIT"),
        ];
        let mut streams = Vec::with_capacity(kinds.len());
        for (kind, name) in kinds {
            match signal(kind) {
                Ok(s) => streams.push((s, name)),
                Err(_) => {
                    let _ = tokio::signal::ctrl_c().await;
                    return "Ctrl-C";
                }
            }
        }
        let waits = streams.iter_mut().map(|(s, name)| {
            Box::pin(async move {
                s.recv().await;
                *name
            })
        });
        futures_select_all(waits).await
    }
    #[cfg(not(unix))]
    {
        let _ = tokio::signal::ctrl_c().await;
        "Ctrl-C"
    }
}

/// The first of several futures to finish (a tiny `select_all`, to need no futures crate).
#[cfg(unix)]
async fn futures_select_all<F: std::future::Future<Output = &'static str> + Unpin>(
    futures: impl IntoIterator<Item = F>,
) -> &'static str {
    let mut futures: Vec<F> = futures.into_iter().collect();
    std::future::poll_fn(move |cx| {
        for f in futures.iter_mut() {
            if let std::task::Poll::Ready(name) = std::pin::Pin::new(f).poll(cx) {
                return std::task::Poll::Ready(name);
            }
        }
        std::task::Poll::Pending
    })
    .await
}

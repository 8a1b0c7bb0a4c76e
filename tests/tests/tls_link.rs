//! The TLS link under traffic in both directions at once: every sample arrives and the link
//! never drops. This is the reproduction of the router's SIGSEGV (issue 19): Zenoh 1.10's
//! TLS link read and wrote one rustls connection from two tasks at once (upstream
//! eclipse-zenoh/zenoh#2557); `patches/zenoh-link-tls` splits the stream instead.

mod deploy;

use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::{Duration, Instant};

use deploy::{EtcOmni, password, skip};
use omni_runtime::ZenohArgs;
use omni_tests::{free_port, unique_robot};
use zenoh::qos::CongestionControl;

/// Samples each side sends, and their size: enough TLS records both ways that the reader
/// and the writer of each connection overlap thousands of times.
const SAMPLES: u64 = 4000;
const PAYLOAD: usize = 4096;

fn config(file: &std::path::Path, args: ZenohArgs) -> zenoh::Config {
    let mut c = omni_runtime::session::config(&ZenohArgs { zenoh: Some(file.into()), ..args })
        .expect("a shipped TLS config");
    // Only the link is under test here, not the policy.
    c.insert_json5("access_control/enabled", "false").expect("access_control");
    c
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_tls_link_carries_traffic_both_ways_without_dropping() {
    omni_runtime::logging::init();
    let etc = EtcOmni::new("tls-both-ways");
    if let Err(why) = etc.make_certs(&[]) {
        return skip("a_tls_link_carries_traffic_both_ways_without_dropping", &why);
    }
    let at = format!("tls/127.0.0.1:{}", free_port());
    let router_args = ZenohArgs { listen: vec![at.clone()], ..Default::default() };
    let _router =
        zenoh::open(config(&etc.config("robot-tls.json5"), router_args)).await.expect("router");
    let client_args = || ZenohArgs {
        connect: vec![at.clone()],
        user: Some("operator".into()),
        credentials: Some(etc.credentials("op.txt", "operator", password("operator"))),
        ..Default::default()
    };
    let laptop = etc.config("laptop-tls.json5");
    let a = zenoh::open(config(&laptop, client_args())).await.expect("client a");
    let b = zenoh::open(config(&laptop, client_args())).await.expect("client b");

    let robot = unique_robot("tls");
    let (a2b, b2a) = (format!("omni/{robot}/state/a2b"), format!("omni/{robot}/state/b2a"));
    let (got_a, got_b) = (Arc::new(AtomicU64::new(0)), Arc::new(AtomicU64::new(0)));
    let count = |n: &Arc<AtomicU64>| {
        let n = n.clone();
        move |_s: zenoh::sample::Sample| {
            n.fetch_add(1, Ordering::Relaxed);
        }
    };
    let _sub_a = a.declare_subscriber(&b2a).callback(count(&got_a)).await.expect("sub a");
    let _sub_b = b.declare_subscriber(&a2b).callback(count(&got_b)).await.expect("sub b");
    let pub_a = a.declare_publisher(a2b).congestion_control(CongestionControl::Block).await;
    let pub_b = b.declare_publisher(b2a).congestion_control(CongestionControl::Block).await;
    let (pub_a, pub_b) = (pub_a.expect("pub a"), pub_b.expect("pub b"));

    // Both subscriptions reach the router before the flood starts.
    let deadline = Instant::now() + Duration::from_secs(10);
    while got_a.load(Ordering::Relaxed) == 0 || got_b.load(Ordering::Relaxed) == 0 {
        assert!(Instant::now() < deadline, "the subscriptions never matched over TLS");
        pub_a.put(vec![0u8; 8]).await.expect("probe a");
        pub_b.put(vec![0u8; 8]).await.expect("probe b");
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
    tokio::time::sleep(Duration::from_millis(100)).await;
    let (base_a, base_b) = (got_a.load(Ordering::Relaxed), got_b.load(Ordering::Relaxed));

    let flood = |p: zenoh::pubsub::Publisher<'static>| {
        tokio::spawn(async move {
            for i in 0..SAMPLES {
                let mut payload = vec![0u8; PAYLOAD];
                payload[..8].copy_from_slice(&i.to_le_bytes());
                p.put(payload).await.expect("put");
            }
        })
    };
    let (fa, fb) = (flood(pub_a), flood(pub_b));
    fa.await.expect("flood a");
    fb.await.expect("flood b");

    let deadline = Instant::now() + Duration::from_secs(60);
    let arrived =
        || (got_b.load(Ordering::Relaxed) - base_b, got_a.load(Ordering::Relaxed) - base_a);
    while arrived() != (SAMPLES, SAMPLES) && Instant::now() < deadline {
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
    assert_eq!(
        arrived(),
        (SAMPLES, SAMPLES),
        "samples lost over a TLS link (a -> b, b -> a): the link dropped under traffic both ways"
    );
}

//! The newest frame wins: a one-slot mailbox between a camera (or the network) and the
//! detector's thread. A frame that arrives while the detector is busy replaces the one
//! waiting, and is counted as dropped, so a slow frame never delays the next and latency
//! never builds up in a queue.

use std::sync::{Condvar, Mutex, MutexGuard};
use std::time::Duration;

#[derive(Debug)]
struct Slot<T> {
    item: Option<T>,
    closed: bool,
    dropped: u64,
}

/// One waiting item at most; [`Newest::put`] replaces it.
#[derive(Debug)]
pub struct Newest<T> {
    slot: Mutex<Slot<T>>,
    ready: Condvar,
}

impl<T> Default for Newest<T> {
    fn default() -> Self {
        Self {
            slot: Mutex::new(Slot { item: None, closed: false, dropped: 0 }),
            ready: Condvar::new(),
        }
    }
}

impl<T> Newest<T> {
    fn lock(&self) -> MutexGuard<'_, Slot<T>> {
        // A panic while holding the lock leaves a consistent slot: go on with it.
        self.slot.lock().unwrap_or_else(|p| p.into_inner())
    }

    /// Leaves `item` for the taker; `true` when it replaced one never taken (a drop).
    pub fn put(&self, item: T) -> bool {
        let mut slot = self.lock();
        let replaced = slot.item.replace(item).is_some();
        if replaced {
            slot.dropped += 1;
        }
        self.ready.notify_one();
        replaced
    }

    /// The waiting item, waiting up to `timeout` for one; `None` on timeout, and once closed
    /// and empty.
    pub fn take(&self, timeout: Duration) -> Option<T> {
        let slot = self.lock();
        let (mut slot, _) = self
            .ready
            .wait_timeout_while(slot, timeout, |s| s.item.is_none() && !s.closed)
            .unwrap_or_else(|p| p.into_inner());
        slot.item.take()
    }

    /// No more items will come: a waiting taker returns.
    pub fn close(&self) {
        self.lock().closed = true;
        self.ready.notify_all();
    }

    pub fn is_closed(&self) -> bool {
        self.lock().closed
    }

    /// Items replaced before they were taken.
    pub fn dropped(&self) -> u64 {
        self.lock().dropped
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::sync::Arc;

    #[test]
    fn the_newest_replaces_the_waiting_one_and_is_counted() {
        let m = Newest::default();
        assert!(!m.put(1));
        assert!(m.put(2));
        assert!(m.put(3));
        assert_eq!(m.take(Duration::ZERO), Some(3));
        assert_eq!(m.take(Duration::ZERO), None);
        assert_eq!(m.dropped(), 2);
    }

    #[test]
    fn a_waiting_taker_gets_the_next_item_and_returns_when_closed() {
        let m = Arc::new(Newest::default());
        let (got, got_rx) = std::sync::mpsc::channel();
        let taker = {
            let m = m.clone();
            std::thread::spawn(move || {
                let _ = got.send(m.take(Duration::from_secs(10)));
                m.take(Duration::from_secs(10))
            })
        };
        m.put("frame");
        assert_eq!(got_rx.recv_timeout(Duration::from_secs(10)), Ok(Some("frame")));
        m.close();
        assert_eq!(taker.join().unwrap(), None);
        assert!(m.is_closed());
    }
}

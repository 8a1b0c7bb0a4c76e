//! 100,000 random byte strings per type: decode never panics, never aborts, and never asks the
//! allocator for more than the decode limit (a counting global allocator watches).

use std::alloc::{GlobalAlloc, Layout, System};
use std::sync::atomic::{AtomicUsize, Ordering};

use omni_protocol::codec::DECODE_LIMIT_BYTES;
use omni_protocol::*;

struct Watch;
static LARGEST: AtomicUsize = AtomicUsize::new(0);

unsafe impl GlobalAlloc for Watch {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        LARGEST.fetch_max(layout.size(), Ordering::Relaxed);
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        unsafe { System.dealloc(ptr, layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        LARGEST.fetch_max(new_size, Ordering::Relaxed);
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

#[global_allocator]
static GLOBAL: Watch = Watch;

/// SplitMix64: a seeded, dependency-free generator, so a failure is reproducible.
struct Rng(u64);
impl Rng {
    fn next(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9e37_79b9_7f4a_7c15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
        z ^ (z >> 31)
    }
}

fn hammer<T: Message>(seed: u64) -> usize {
    let mut rng = Rng(seed);
    let mut accepted = 0;
    let mut buf = Vec::with_capacity(128);
    for i in 0..100_000 {
        buf.clear();
        let len = (rng.next() % 96) as usize;
        for _ in 0..len {
            buf.push(rng.next() as u8);
        }
        // Half the inputs carry the right version byte, so bincode itself gets exercised.
        if i % 2 == 0 && !buf.is_empty() {
            buf[0] = T::VERSION;
        }
        LARGEST.store(0, Ordering::Relaxed);
        if decode::<T>(&buf).is_ok() {
            accepted += 1;
        }
        let largest = LARGEST.load(Ordering::Relaxed);
        assert!(
            largest <= DECODE_LIMIT_BYTES,
            "{}: decoding {len} bytes allocated {largest} bytes",
            T::TYPE_NAME
        );
    }
    accepted
}

#[test]
fn random_bytes_never_panic_or_overallocate() {
    hammer::<Goal>(1);
    hammer::<GoalStatus>(2);
    hammer::<TwistCmd>(3);
    hammer::<EStop>(4);
    hammer::<WheelDutyCmd>(5);
    hammer::<WheelState>(6);
    hammer::<PoseEstimate>(7);
    hammer::<EStopRelease>(8);
    hammer::<BridgeStatus>(9);
    hammer::<LandmarkDetections>(10);
    hammer::<LandmarkMapState>(12);
    hammer::<ParamChange>(14);
    // In the same test: the allocation watch is global, a test beside it would disturb it.
    random_detection_lists(11);
    random_landmark_lists(13);
}

/// Random bytes behind a valid start of a map (version, header, flag, counts, a length around
/// 64), so the decoder gets as far as the landmarks themselves.
fn random_landmark_lists(seed: u64) {
    let mut rng = Rng(seed);
    for _ in 0..100_000 {
        let mut buf = vec![LandmarkMapState::VERSION, 1, 2, 1, 0, 0, 0, 0, (rng.next() % 70) as u8];
        let len = (rng.next() % 400) as usize;
        buf.extend((0..len).map(|_| rng.next() as u8));
        LARGEST.store(0, Ordering::Relaxed);
        let _ = decode::<LandmarkMapState>(&buf);
        let largest = LARGEST.load(Ordering::Relaxed);
        assert!(largest <= DECODE_LIMIT_BYTES, "decoding {len} bytes allocated {largest} bytes");
    }
}

/// Random bytes behind a valid start of a detection list (version, header, stamp, a length
/// around 64), so the decoder gets as far as the detections themselves.
fn random_detection_lists(seed: u64) {
    let mut rng = Rng(seed);
    for _ in 0..100_000 {
        let mut buf = vec![LandmarkDetections::VERSION, 1, 2, 3, (rng.next() % 70) as u8];
        let len = (rng.next() % 400) as usize;
        buf.extend((0..len).map(|_| rng.next() as u8));
        LARGEST.store(0, Ordering::Relaxed);
        let _ = decode::<LandmarkDetections>(&buf);
        let largest = LARGEST.load(Ordering::Relaxed);
        assert!(largest <= DECODE_LIMIT_BYTES, "decoding {len} bytes allocated {largest} bytes");
    }
}

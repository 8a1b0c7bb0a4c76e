//! The reader's memory does not grow with the file: peak heap while streaming a ~40 MB
//! recording is about that of a ~2 MB one, complete or cut short (measured by a counting
//! global allocator; this file is its own test binary, with one test, so nothing else
//! allocates meanwhile).

use std::alloc::{GlobalAlloc, Layout, System};
use std::io::{Read as _, Write as _};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicUsize, Ordering};

use omni_bag::info::Summarizer;
use omni_bag::{BagReader, McapWriter};
use omni_protocol::codec::Message as _;
use omni_protocol::{Header, Pose2, PoseEstimate, Twist2};

struct Counting;

static CURRENT: AtomicUsize = AtomicUsize::new(0);
static PEAK: AtomicUsize = AtomicUsize::new(0);

// SAFETY: forwards to the system allocator; only counts.
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        // SAFETY: same contract as ours.
        let p = unsafe { System.alloc(layout) };
        if !p.is_null() {
            let now = CURRENT.fetch_add(layout.size(), Ordering::Relaxed) + layout.size();
            PEAK.fetch_max(now, Ordering::Relaxed);
        }
        p
    }

    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: same contract as ours.
        unsafe { System.dealloc(ptr, layout) };
        CURRENT.fetch_sub(layout.size(), Ordering::Relaxed);
    }
}

#[global_allocator]
static ALLOC: Counting = Counting;

/// A recording of about `bytes`: poses as JSON and 2 kB raw blobs, received 10 ms apart.
fn write_recording(path: &Path, bytes: u64) {
    let mut w = McapWriter::create(path).unwrap();
    let blob = vec![0x5au8; 2000];
    let mut seq = 0u64;
    while w.bytes() < bytes {
        let t = 1_000_000_000 + seq * 10_000_000;
        let p = PoseEstimate {
            header: Header::new(seq, t),
            pose: Pose2::new(seq as f64 * 1e-3, 0.5, 0.25),
            twist: Twist2::new(0.1, 0.0, 0.0),
        };
        let payload = omni_protocol::encode(&p);
        w.write_sample("omni/m/state/pose", PoseEstimate::ENCODING, &payload, t).unwrap();
        w.write_sample("omni/m/blob", "application/octet-stream", &blob, t + 1).unwrap();
        seq += 1;
        if seq.is_multiple_of(50) {
            // Like the recorder's timer.
            w.flush().unwrap();
        }
    }
    w.finish().unwrap();
}

/// Streams `path` to the end (as `omni info` does); (messages, peak heap above the start).
fn peak_while_reading(path: &Path) -> (u64, usize) {
    let base = CURRENT.load(Ordering::Relaxed);
    PEAK.store(base, Ordering::Relaxed);
    let mut reader = BagReader::open(path).unwrap();
    let mut summary = Summarizer::default();
    for m in reader.by_ref() {
        summary.push(&m);
    }
    let s = summary.finish(reader.truncated().map(str::to_owned));
    drop(reader);
    (s.messages, PEAK.load(Ordering::Relaxed) - base)
}

#[test]
fn peak_heap_does_not_grow_with_the_file() {
    let dir =
        PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join(format!("bag-mem-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let (small, big, cut) = (dir.join("small.mcap"), dir.join("big.mcap"), dir.join("cut.mcap"));
    write_recording(&small, 2_000_000);
    write_recording(&big, 40_000_000);
    // The big one cut mid-file, as a kill -9 leaves it (copied in small pieces).
    {
        let len = std::fs::metadata(&big).unwrap().len();
        let mut from = std::fs::File::open(&big).unwrap().take(len / 2 + 777);
        let mut to = std::fs::File::create(&cut).unwrap();
        std::io::copy(&mut from, &mut to).unwrap();
        to.flush().unwrap();
    }
    let (n_small, peak_small) = peak_while_reading(&small);
    let (n_big, peak_big) = peak_while_reading(&big);
    let (n_cut, peak_cut) = peak_while_reading(&cut);
    let size = |p: &Path| std::fs::metadata(p).unwrap().len();
    eprintln!(
        "peak heap while reading: small {} B file, {n_small} messages: {peak_small} B; \
         big {} B, {n_big} messages: {peak_big} B; cut {} B, {n_cut} messages: {peak_cut} B",
        size(&small),
        size(&big),
        size(&cut)
    );
    assert!(n_big > 15 * n_small, "{n_big} vs {n_small}");
    assert!(n_cut > n_big / 3 && n_cut < n_big, "{n_cut} of {n_big}");
    // One chunk (~512 kB) in memory, a few times over at most: not the 40 MB file.
    const MARGIN: usize = 256 * 1024;
    const ABSOLUTE: usize = 4 * 1024 * 1024;
    assert!(peak_big <= peak_small + MARGIN, "big {peak_big} B vs small {peak_small} B");
    assert!(peak_cut <= peak_small + MARGIN, "cut {peak_cut} B vs small {peak_small} B");
    assert!(peak_big < ABSOLUTE && peak_cut < ABSOLUTE, "{peak_big} B, {peak_cut} B");
    let _ = std::fs::remove_dir_all(&dir);
}

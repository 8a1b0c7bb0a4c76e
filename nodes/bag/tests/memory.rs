//! The reader's memory does not grow with the file: peak heap while streaming a ~60 MB
//! recording is that of a ~2 MB one within a few kB, and a 20 MB and a 60 MB one differ by
//! less than one chunk index's worth per chunk (measured by a counting global allocator;
//! this file is its own test binary, with one test, so nothing else allocates meanwhile).
//! Files whose chunks overlap in time (neighbours only, or many) still read in log-time order.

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

/// A recording of about `bytes`: poses as JSON and 2 kB raw blobs, 10 ms apart, received at
/// `clock(seq)` ns.
fn write_recording(path: &Path, bytes: u64, clock: impl Fn(u64) -> u64) -> u64 {
    let mut w = McapWriter::create(path).unwrap();
    let blob = vec![0x5au8; 2000];
    let mut seq = 0u64;
    while w.bytes() < bytes {
        let t = clock(seq);
        let p = PoseEstimate {
            header: Header::new(seq, t),
            pose: Pose2::new(seq as f64 * 1e-3, 0.5, 0.25),
            twist: Twist2::new(0.1, 0.0, 0.0),
            gaps: 0,
            last_gap_s: 0.0,
            covariance: [0.0; 6],
            through: None,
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
    let messages = w.messages();
    w.finish().unwrap();
    messages
}

/// Receive times 10 ms apart, in order.
fn steady(seq: u64) -> u64 {
    1_000_000_000 + seq * 10_000_000
}

/// Streams `path` to the end (as `omni info` does); (messages, peak heap above the start,
/// whether log times never went back).
fn peak_while_reading(path: &Path) -> (u64, usize, bool) {
    let base = CURRENT.load(Ordering::Relaxed);
    PEAK.store(base, Ordering::Relaxed);
    let mut reader = BagReader::open(path).unwrap();
    let mut summary = Summarizer::default();
    let (mut last_ns, mut ordered) = (0, true);
    for m in reader.by_ref() {
        ordered &= m.log_time_ns >= last_ns;
        last_ns = m.log_time_ns;
        summary.push(&m);
    }
    let s = summary.finish(reader.truncated().map(str::to_owned));
    drop(reader);
    (s.messages, PEAK.load(Ordering::Relaxed) - base, ordered)
}

#[test]
fn peak_heap_does_not_grow_with_the_file() {
    let dir =
        PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join(format!("bag-mem-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = |name: &str| dir.join(name);
    let (small, mid, big, cut) =
        (path("small.mcap"), path("mid.mcap"), path("big.mcap"), path("cut.mcap"));
    let (jittered, stepped) = (path("jittered.mcap"), path("stepped.mcap"));
    write_recording(&small, 2_000_000, steady);
    write_recording(&mid, 20_000_000, steady);
    write_recording(&big, 60_000_000, steady);
    // Each chunk's first sample stamped 20 ms before the previous chunk's last: neighbours
    // overlap, as when two threads stamp receive times and a flush falls between them.
    let written_jittered = write_recording(&jittered, 60_000_000, |seq| {
        steady(seq) - if seq > 0 && seq.is_multiple_of(50) { 20_000_000 } else { 0 }
    });
    // The wall clock steps back 30 s every 2000 samples (20 s): chunks overlap in log time.
    let written_stepped = write_recording(&stepped, 20_000_000, |seq| {
        100_000_000_000 + steady(seq) - 30_000_000_000 * (seq / 2000)
    });
    // The big one cut mid-file, as a kill -9 leaves it (copied in small pieces).
    {
        let len = std::fs::metadata(&big).unwrap().len();
        let mut from = std::fs::File::open(&big).unwrap().take(len / 2 + 777);
        let mut to = std::fs::File::create(&cut).unwrap();
        std::io::copy(&mut from, &mut to).unwrap();
        to.flush().unwrap();
    }
    let (n_small, peak_small, ordered_small) = peak_while_reading(&small);
    let (n_mid, peak_mid, ordered_mid) = peak_while_reading(&mid);
    let (n_big, peak_big, ordered_big) = peak_while_reading(&big);
    let (n_cut, peak_cut, _) = peak_while_reading(&cut);
    let (n_jittered, peak_jittered, ordered_jittered) = peak_while_reading(&jittered);
    let (n_stepped, peak_stepped, ordered_stepped) = peak_while_reading(&stepped);
    let size = |p: &Path| std::fs::metadata(p).unwrap().len();
    eprintln!(
        "peak heap while reading: small {} B file, {n_small} messages: {peak_small} B; \
         mid {} B, {n_mid} messages: {peak_mid} B; big {} B, {n_big} messages: {peak_big} B; \
         cut {} B, {n_cut} messages: {peak_cut} B; jittered {} B, {n_jittered} messages: \
         {peak_jittered} B; stepped clock {} B, {n_stepped} messages: {peak_stepped} B",
        size(&small),
        size(&mid),
        size(&big),
        size(&cut),
        size(&jittered),
        size(&stepped)
    );
    assert!(n_big > 25 * n_small && n_big > 2 * n_mid, "{n_big} vs {n_mid} vs {n_small}");
    assert!(n_cut > n_big / 3 && n_cut < n_big, "{n_cut} of {n_big}");
    assert!(ordered_small && ordered_mid && ordered_big);
    // Constant: a few kB of slack for allocator rounding, nothing per chunk (a 60 MB file
    // has ~550 chunks; 100 bytes of index each would be 55 kB).
    const MARGIN: usize = 64 * 1024;
    const PER_CHUNK_SLACK: usize = 16 * 1024;
    assert!(peak_big <= peak_small + MARGIN, "big {peak_big} B vs small {peak_small} B");
    assert!(peak_mid <= peak_small + MARGIN, "mid {peak_mid} B vs small {peak_small} B");
    assert!(peak_big.abs_diff(peak_mid) < PER_CHUNK_SLACK, "big {peak_big} B vs mid {peak_mid} B");
    assert!(peak_cut <= peak_small + MARGIN, "cut {peak_cut} B vs small {peak_small} B");
    // A chunk (~110 kB here, 512 kB at most) in memory a few times over: not the file.
    const ABSOLUTE: usize = 4 * 1024 * 1024;
    assert!(peak_big < ABSOLUTE && peak_cut < ABSOLUTE, "{peak_big} B, {peak_cut} B");
    // Neighbours that overlap are merged two chunks at a time: constant too.
    assert_eq!(n_jittered, written_jittered);
    assert!(ordered_jittered, "a file with jittered chunk ends read out of log-time order");
    assert!(peak_jittered <= peak_small + MARGIN, "{peak_jittered} B vs small {peak_small} B");
    // Overlapping chunks: every message, in log-time order (memory then grows with the number
    // of chunks, see the reader's docs, but stays far below the file).
    assert_eq!(n_stepped, written_stepped);
    assert!(ordered_stepped, "a file with overlapping chunks read out of log-time order");
    assert!(peak_stepped < ABSOLUTE, "{peak_stepped} B");
    let _ = std::fs::remove_dir_all(&dir);
}

//! The EKF allocates nothing per wheel state or detection, localizing or mapping: the
//! lockstep runs the estimator every tick (its `a_tick_allocates_nothing`), and a camera in
//! it will too.

use std::f64::consts::{FRAC_PI_2, PI};

use omni_estimator::{Estimator, Measurement, SlamConfig};
use omni_landmarks::{CameraMount, Landmark, LandmarkMap, observe};
use omni_mecanum::integrate_body_twist;
use omni_protocol::{Pose2, Twist2, WheelState};

mod common;

use common::{G, Wheels};

/// Counts allocations made on threads that asked to be counted.
struct CountingAlloc;

thread_local! {
    static COUNTING: std::cell::Cell<bool> = const { std::cell::Cell::new(false) };
    static ALLOCATIONS: std::cell::Cell<u64> = const { std::cell::Cell::new(0) };
}

unsafe impl std::alloc::GlobalAlloc for CountingAlloc {
    unsafe fn alloc(&self, layout: std::alloc::Layout) -> *mut u8 {
        if COUNTING.with(|c| c.get()) {
            ALLOCATIONS.with(|n| n.set(n.get() + 1));
        }
        // SAFETY: forwarded unchanged to the system allocator.
        unsafe { std::alloc::System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: std::alloc::Layout) {
        // SAFETY: forwarded unchanged to the system allocator.
        unsafe { std::alloc::System.dealloc(ptr, layout) }
    }
}

#[global_allocator]
static ALLOC: CountingAlloc = CountingAlloc;

fn counted<R>(f: impl FnOnce() -> R) -> R {
    COUNTING.with(|c| c.set(true));
    let r = f();
    COUNTING.with(|c| c.set(false));
    r
}

/// A wheel state, its stamp, and the detections (capture time, views) delivered after it.
type Tick = (WheelState, f64, Vec<(f64, Vec<Measurement>)>);

fn tags() -> [Landmark; 4] {
    let tag = |id, x_m, y_m, yaw_rad| Landmark { id, x_m, y_m, yaw_rad, size_m: 0.16 };
    [
        tag(1, 0.5, -0.7, FRAC_PI_2),
        tag(2, 1.7, 0.5, PI),
        tag(3, 0.5, 1.7, -FRAC_PI_2),
        tag(4, -0.7, 0.5, 0.0),
    ]
}

/// A square driven three times past four tags: each wheel state, and the detections (captured
/// every fifth) to deliver after it, 0.3 s late.
fn drive(mount: CameraMount) -> Vec<Tick> {
    let tags = tags();
    let mut w = Wheels::default();
    let (mut t, mut truth, mut held) = (0.0, Pose2::default(), Twist2::ZERO);
    let mut out = vec![(w.sample(held, t), t, Vec::new())];
    let mut captured: Vec<(f64, Vec<Measurement>)> = Vec::new();
    let side = (250, Twist2::new(0.2, 0.0, 0.0));
    let turn = (157, Twist2::new(0.0, 0.0, 0.5));
    for (steps, body) in (0..12).flat_map(|_| [side, turn]) {
        for _ in 0..steps {
            truth = integrate_body_twist(truth, held, 0.02);
            t += 0.02;
            held = body;
            let s = w.sample(body, t);
            if out.len().is_multiple_of(5) {
                let view = tags
                    .iter()
                    .map(|l| Measurement {
                        id: l.id,
                        obs: observe(truth, mount, l),
                        sigma: [0.0; 3],
                    })
                    .filter(|m| m.obs.bearing_rad.abs() < 0.6 && m.obs.range_m < 2.5)
                    .collect();
                captured.push((t, view));
            }
            let due = captured.iter().take_while(|(c, _)| c + 0.3 <= t + 1e-9).count();
            out.push((s, t, captured.drain(..due).collect()));
        }
    }
    out
}

fn run(mut e: Estimator, drive: &[Tick]) -> Estimator {
    // The first lap warms up whatever grows (a SLAM map's first landmarks fit the room made
    // for them anyway); the rest is counted.
    let warm = drive.len() / 3;
    for (i, (s, t, due)) in drive.iter().enumerate() {
        let step = |e: &mut Estimator| {
            e.advance_to(*t - 0.005);
            e.on_wheels(s, *t);
            for (captured, view) in due {
                e.on_landmarks(*captured, view);
            }
        };
        if i < warm { step(&mut e) } else { counted(|| step(&mut e)) }
    }
    e
}

#[test]
fn localizing_and_mapping_allocate_nothing_per_tick() {
    let mount = CameraMount { x_m: 0.08, y_m: 0.0, yaw_rad: 0.0 };
    let d = drive(mount);
    // The counter counts.
    counted(|| drop(std::hint::black_box(Vec::<u8>::with_capacity(8))));
    assert_eq!(ALLOCATIONS.with(|n| n.replace(0)), 1);
    let map = LandmarkMap::new(&tags());
    let localize = run(Estimator::new(G, Pose2::default()).with_landmarks(&map, mount), &d);
    assert_eq!(ALLOCATIONS.with(|n| n.get()), 0, "localizing allocated");
    let c = localize.landmark_counts();
    assert!(c.used > 500 && c.too_late == 0, "{c:?}");
    let slam = run(Estimator::new(G, Pose2::default()).with_slam(SlamConfig::default(), mount), &d);
    assert_eq!(ALLOCATIONS.with(|n| n.get()), 0, "mapping allocated");
    let c = slam.landmark_counts();
    assert!(c.used > 500 && c.too_late == 0, "{c:?}");
}

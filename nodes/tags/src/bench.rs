//! Seeing the tags, measured (issue 15's targets): the rendered grid's accuracy at three noise
//! and blur settings, then the cost of one 640 x 480 frame: rendering it, and seeing it
//! (detect, refine, solve) on one core. Prints markdown tables for BENCHMARKS.md. One
//! implementation for both ways of running it:
//!
//!   omni bench tags
//!   cargo bench -p omni-tags --bench tags
//!   OMNI_TAGS_DUMP=DIR cargo bench -p omni-tags --bench tags   # also writes the grid's frames
//!                                  (PGM) and truth.csv (id, range, corners), for other detectors

use std::time::Instant;

use crate::grid;
use crate::{DetectorOptions, PinholeCamera, RenderOptions, TagSight, render};
use omni_landmarks::{CameraMount, Landmark, LandmarkMap};
use omni_mecanum::Rng;
use omni_protocol::Pose2;

/// What can stop the benchmark: a detector that cannot start, a dump that cannot be written.
pub type BenchError = Box<dyn std::error::Error>;

/// Runs the whole benchmark, printing its tables.
pub fn run() -> Result<(), BenchError> {
    let camera = PinholeCamera::ideal(640, 480, 70f64.to_radians());
    for (noise, blur, decimate) in
        [(0.0, 0.0, 1.0), (2.0, 0.5, 1.0), (4.0, 1.0, 1.0), (2.0, 0.5, 2.0)]
    {
        let options =
            RenderOptions { noise_sigma: noise, blur_sigma_px: blur, ..RenderOptions::default() };
        let detector = DetectorOptions { decimate, ..DetectorOptions::default() };
        let outcomes = grid::run(&camera, 0.16, &options, detector, 15)?;
        println!(
            "noise {noise} grey levels, blur {blur} px, decimate {decimate}:\n\n{}",
            grid::table(&outcomes)
        );
    }

    corners_and_dump(&camera)?;

    // A frame with three tags at 1-2 m, as the closed-loop course sees them.
    let map = LandmarkMap::new(&[
        Landmark { id: 1, x_m: 1.2, y_m: 0.3, yaw_rad: 3.0, size_m: 0.16 },
        Landmark { id: 2, x_m: 2.0, y_m: -0.5, yaw_rad: 2.6, size_m: 0.16 },
        Landmark { id: 3, x_m: 1.6, y_m: 0.9, yaw_rad: -2.7, size_m: 0.16 },
    ]);
    let mut rng = Rng::new(1);
    let options = RenderOptions::default();
    let robot = Pose2::new(0.0, 0.0, 0.0);
    let n = 60;
    let t = Instant::now();
    let mut frames = Vec::new();
    for _ in 0..n {
        frames.push(render(&camera, CameraMount::CENTRE, robot, &map, &options, &mut || {
            rng.normal()
        }));
    }
    let render_ms = t.elapsed().as_secs_f64() * 1000.0 / f64::from(n);
    println!("| 640 x 480, 3 tags at 1.2-2.1 m | per frame | tags seen |\n|---|---|---|");
    println!("| render (noise 2, blur 0.5 px) | {render_ms:.1} ms | |");
    for decimate in [1.0, 2.0] {
        let options = DetectorOptions { decimate, ..DetectorOptions::default() };
        let mut sight = TagSight::new(options, camera, map.clone())?;
        let mut times = Vec::new();
        let mut seen = 0;
        for f in &frames {
            let t = Instant::now();
            seen += sight.look(&f.image).detections.len();
            times.push(t.elapsed().as_secs_f64() * 1000.0);
        }
        times.sort_by(f64::total_cmp);
        let p = |q: f64| times[((times.len() - 1) as f64 * q).round() as usize];
        println!(
            "| see (detect, refine, solve), one thread, decimate {decimate} | p50 {:.1} ms, p99 {:.1} ms, max {:.1} ms: {:.0} frames/s at p50 | {seen} of {} |",
            p(0.5),
            p(0.99),
            p(1.0),
            1000.0 / p(0.5),
            3 * frames.len()
        );
    }
    Ok(())
}

/// The detector's corners, and the refined ones, against where the grid's tags were drawn
/// (noise 2, blur 0.5 px): RMS over every corner of every frame found, pixels. With
/// `OMNI_TAGS_DUMP` set, the frames and their truth go to that directory.
fn corners_and_dump(camera: &PinholeCamera) -> Result<(), BenchError> {
    use omni_landmarks::Landmark;
    use std::f64::consts::PI;
    let dump = std::env::var_os("OMNI_TAGS_DUMP").map(std::path::PathBuf::from);
    let mut truth_csv =
        String::from("file,id,range_m,bearing_deg,incidence_deg,x0,y0,x1,y1,x2,y2,x3,y3\n");
    if let Some(d) = &dump {
        std::fs::create_dir_all(d)?;
    }
    let mut rng = Rng::new(15);
    let mut detector =
        crate::TagDetector::new(DetectorOptions { decimate: 1.0, ..DetectorOptions::default() })?;
    let mut decimated = crate::TagDetector::new(DetectorOptions::default())?;
    let (mut raw_sq, mut refined_sq, mut n, mut found, mut frames) = (0.0, 0.0, 0usize, 0, 0);
    let (mut found2, mut raw2_sq, mut n2) = (0, 0.0, 0usize);
    let mut times = Vec::new();
    let mut times2 = Vec::new();
    for (i, case) in grid::cases().enumerate() {
        let b = case.bearing_deg.to_radians();
        let tag = Landmark {
            id: i as u32,
            x_m: case.range_m * b.cos(),
            y_m: case.range_m * b.sin(),
            yaw_rad: omni_mecanum::wrap_angle(b + PI + case.incidence_deg.to_radians()),
            size_m: 0.16,
        };
        let map = LandmarkMap::new(&[tag]);
        let frame = render(
            camera,
            CameraMount::CENTRE,
            Pose2::new(0.0, 0.0, 0.0),
            &map,
            &RenderOptions::default(),
            &mut || rng.normal(),
        );
        frames += 1;
        let Some(drawn) = frame.tags.first() else { continue };
        if let Some(d) = &dump {
            let name = format!("frame-{i:03}.pgm");
            frame.image.write_pgm(&d.join(&name))?;
            let c: Vec<String> = drawn
                .corners_px
                .iter()
                .flat_map(|p| [p[0].to_string(), p[1].to_string()])
                .collect();
            truth_csv += &format!(
                "{name},{},{},{},{},{}\n",
                tag.id,
                case.range_m,
                case.bearing_deg,
                case.incidence_deg,
                c.join(",")
            );
        }
        let t = Instant::now();
        let seen2 = decimated.detect(&frame.image);
        times2.push(t.elapsed().as_secs_f64() * 1e3);
        if let Some(t) = seen2.iter().find(|t| t.id == tag.id) {
            found2 += 1;
            raw2_sq += squared_error(&t.corners_px, &drawn.corners_px);
            n2 += 4;
        }
        let t = Instant::now();
        let seen = detector.detect(&frame.image);
        times.push(t.elapsed().as_secs_f64() * 1e3);
        let Some(t) = seen.iter().find(|t| t.id == tag.id) else { continue };
        found += 1;
        let refined = crate::refine_corners(&frame.image, camera, &t.corners_px);
        raw_sq += squared_error(&t.corners_px, &drawn.corners_px);
        refined_sq += squared_error(&refined, &drawn.corners_px);
        n += 4;
    }
    times.sort_by(f64::total_cmp);
    times2.sort_by(f64::total_cmp);
    println!(
        "| the grid's {frames} frames, noise 2, blur 0.5 px | found | corner RMS | detect p50 |\n|---|---|---|---|"
    );
    println!(
        "| AprilTag 3 (C), decimate 2 (the default) | {found2} | {:.3} px | {:.2} ms |",
        (raw2_sq / n2.max(1) as f64).sqrt(),
        times2[times2.len() / 2]
    );
    println!(
        "| AprilTag 3 (C), decimate 1 | {found} | {:.3} px | {:.2} ms |",
        (raw_sq / n as f64).sqrt(),
        times[times.len() / 2]
    );
    println!(
        "| the same, corners refined (`refine_corners`) | {found} | {:.3} px | |\n",
        (refined_sq / n as f64).sqrt()
    );
    if let Some(d) = &dump {
        std::fs::write(d.join("truth.csv"), truth_csv)?;
        println!("wrote {frames} frames and truth.csv to {}", d.display());
    }
    Ok(())
}

/// The sum over four corners of the squared distance between `a`'s and `b`'s, px^2.
fn squared_error(a: &[[f64; 2]; 4], b: &[[f64; 2]; 4]) -> f64 {
    a.iter().zip(b).map(|(p, q)| (p[0] - q[0]).powi(2) + (p[1] - q[1]).powi(2)).sum()
}

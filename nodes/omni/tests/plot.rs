//! `omni plot` and `omni::plot::write_trajectory`: pictures that have what Figure 2 has.

use std::path::{Path, PathBuf};
use std::process::Command;

use omni::plot::{
    TrajectoryPlot, TrajectorySample, WheelPlot, WheelSample, write_trajectory, write_wheels,
};
use omni_protocol::Pose2;

fn out_dir(name: &str) -> PathBuf {
    let dir =
        Path::new(env!("CARGO_TARGET_TMPDIR")).join(format!("plot-{name}-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

/// The seed course, driven crudely: straight lines, turning on the way.
fn course() -> TrajectoryPlot {
    let waypoints = [
        (-1.0, 0.0, 0.0),
        (-1.0, 1.0, 1.57),
        (-2.0, 1.0, 0.0),
        (-2.0, 2.0, -1.57),
        (-1.0, 1.0, -0.78),
        (0.0, 0.0, 0.0),
    ]
    .map(|(x, y, t)| Pose2::new(x, y, t));
    let mut samples = Vec::new();
    let mut from = Pose2::new(0.0, 0.0, 0.0);
    let mut t_s = 0.0;
    for w in waypoints {
        for k in 1..=40 {
            let f = k as f64 / 40.0;
            let p = Pose2::new(
                from.x + f * (w.x - from.x),
                from.y + f * (w.y - from.y),
                from.theta + f * (w.theta - from.theta),
            );
            t_s += 0.05;
            samples.push(TrajectorySample {
                t_s,
                estimate: p,
                truth: Some(Pose2::new(p.x * 1.02, p.y * 0.98, p.theta)),
                covariance: None,
            });
        }
        from = w;
    }
    TrajectoryPlot {
        title: "seed course".into(),
        samples,
        waypoints: waypoints.to_vec(),
        ..Default::default()
    }
}

fn png_rgb(path: &Path) -> (u32, u32, Vec<u8>) {
    let decoder = png::Decoder::new(std::io::BufReader::new(std::fs::File::open(path).unwrap()));
    let mut reader = decoder.read_info().unwrap();
    let mut buf = vec![0; reader.output_buffer_size().unwrap()];
    let info = reader.next_frame(&mut buf).unwrap();
    assert_eq!(info.color_type, png::ColorType::Rgb);
    buf.truncate(info.buffer_size());
    (info.width, info.height, buf)
}

fn count_pixels(rgb: &[u8], want: [u8; 3]) -> usize {
    rgb.chunks_exact(3).filter(|p| p == &want).count()
}

#[test]
fn trajectory_png_has_dots_arrows_stars_and_text() {
    let dir = out_dir("png");
    let path = dir.join("course.png");
    write_trajectory(&path, &course()).unwrap();
    let (w, h, rgb) = png_rgb(&path);
    assert_eq!((w, h), (900, 900));
    // Estimate dots (red), heading arrows (green), waypoint stars (blue), truth (dark).
    assert!(count_pixels(&rgb, [214, 39, 40]) > 2000, "red estimate dots");
    assert!(count_pixels(&rgb, [44, 160, 44]) > 300, "green heading arrows");
    assert!(count_pixels(&rgb, [31, 90, 200]) > 300, "blue waypoint stars");
    assert!(count_pixels(&rgb, [40, 40, 40]) > 100, "truth dots");
    // Text is rasterised from the bundled font: dark anti-aliased pixels in the title band.
    let title_band = &rgb[..(w as usize * 30 * 3)];
    assert!(
        title_band.chunks_exact(3).filter(|p| p[0] < 100 && p[1] < 100 && p[2] < 100).count() > 50,
        "title text"
    );
}

#[test]
fn trajectory_svg_has_the_figure_2_elements() {
    let dir = out_dir("svg");
    let path = dir.join("course.svg");
    write_trajectory(&path, &course()).unwrap();
    let svg = std::fs::read_to_string(&path).unwrap();
    assert!(svg.starts_with("<svg"), "{}", &svg[..40.min(svg.len())]);
    for text in [
        "x (m)",
        "y (m)",
        "estimate",
        "truth (simulator)",
        "heading",
        "waypoints",
        "seed course",
        "2, 5",
    ] {
        assert!(svg.contains(text), "missing {text:?}");
    }
    assert!(svg.matches("<circle").count() >= 240, "a dot per step");
    assert!(svg.contains("<polygon"), "stars");
}

#[test]
fn equal_aspect_one_metre_is_as_long_on_both_axes() {
    // A long thin run: the y range must grow to keep metres square.
    let samples = (0..100)
        .map(|i| TrajectorySample {
            t_s: i as f64,
            estimate: Pose2::new(i as f64 * 0.05, 0.0, 0.0),
            truth: None,
            covariance: None,
        })
        .collect();
    let plot = TrajectoryPlot { title: "thin".into(), samples, ..Default::default() };
    let dir = out_dir("aspect");
    let path = dir.join("thin.png");
    write_trajectory(&path, &plot).unwrap();
    let (w, _h, rgb) = png_rgb(&path);
    // The red dots lie on one row band in the middle, spanning most of the width.
    // Away from the edges, where the legend sits.
    let red: Vec<(usize, usize)> = rgb
        .chunks_exact(3)
        .enumerate()
        .filter(|(_, p)| *p == [214, 39, 40])
        .map(|(i, _)| (i % w as usize, i / w as usize))
        .filter(|(x, _)| (150..550).contains(x))
        .collect();
    let (xmin, xmax) =
        (red.iter().map(|p| p.0).min().unwrap(), red.iter().map(|p| p.0).max().unwrap());
    let (ymin, ymax) =
        (red.iter().map(|p| p.1).min().unwrap(), red.iter().map(|p| p.1).max().unwrap());
    assert!(xmax - xmin > 350, "{xmin}..{xmax}");
    assert!(ymax - ymin < 12, "a straight line stays a line: {ymin}..{ymax}");
}

#[test]
fn wheels_png_and_svg() {
    let samples = (0..200)
        .map(|i| {
            let t = i as f64 * 0.05;
            let d = 100.0 * (t).sin();
            WheelSample {
                t_s: t,
                duty: [d, -d, d * 0.5, 0.0],
                omega: Some([d * 0.14, -d * 0.14, d * 0.07, 0.0]),
            }
        })
        .collect();
    let plot = WheelPlot { title: "wheels".into(), samples };
    let dir = out_dir("wheels");
    write_wheels(&dir.join("w.png"), &plot).unwrap();
    let (w, h, _) = png_rgb(&dir.join("w.png"));
    assert_eq!((w, h), (1200, 800));
    write_wheels(&dir.join("w.svg"), &plot).unwrap();
    let svg = std::fs::read_to_string(dir.join("w.svg")).unwrap();
    for text in ["duty", "wheel speed", "omega (rad/s)", "t (s)", "\nfl\n", "\nrr\n"] {
        assert!(svg.contains(text), "missing {text:?}");
    }
}

#[test]
fn nothing_to_plot_and_bad_extensions_are_errors() {
    let dir = out_dir("errors");
    let err = write_trajectory(&dir.join("e.svg"), &TrajectoryPlot::default()).unwrap_err();
    assert!(err.is::<omni::BadInput>(), "{err}");
    let err = write_trajectory(&dir.join("e.gif"), &course()).unwrap_err();
    assert!(err.to_string().contains(".svg or .png"), "{err}");
}

const CSV: &str = "t,x,y,theta,truth_x,truth_y,truth_theta,vx,vy,wz,duty_fl,duty_fr,duty_rl,duty_rr\n\
0.05,0.0,0.0,0.0,0.0,0.0,0.0,0.1,0.0,0.0,20,20,20,20\n\
0.10,0.01,0.0,0.0,0.01,0.0,0.0,0.1,0.0,0.0,20,20,20,20\n\
0.15,0.02,0.001,0.05,0.02,0.0,0.04,0.1,0.0,0.1,25,15,25,15\n";

fn omni(args: &[&str]) -> (i32, String) {
    let out = Command::new(env!("CARGO_BIN_EXE_omni")).args(args).output().unwrap();
    (out.status.code().unwrap_or(-1), String::from_utf8_lossy(&out.stderr).into_owned())
}

#[test]
fn omni_plot_reads_the_simulate_csv() {
    let dir = out_dir("csv");
    let csv = dir.join("run.csv");
    std::fs::write(&csv, CSV).unwrap();
    let (svg, png) = (dir.join("run.svg"), dir.join("wheels.png"));
    let (code, err) = omni(&["plot", csv.to_str().unwrap(), "-o", svg.to_str().unwrap()]);
    assert_eq!(code, 0, "{err}");
    assert!(err.contains("3 poses"), "{err}");
    let course = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../configs/courses/seed-sim.toml");
    let (code, err) = omni(&[
        "plot",
        csv.to_str().unwrap(),
        "-o",
        svg.to_str().unwrap(),
        "--course",
        course.to_str().unwrap(),
    ]);
    assert_eq!(code, 0, "{err}");
    assert!(err.contains("6 waypoints"), "{err}");
    let (code, err) =
        omni(&["plot", csv.to_str().unwrap(), "-o", png.to_str().unwrap(), "--wheels"]);
    assert_eq!(code, 0, "{err}");
    assert_eq!(png_rgb(&png).0, 1200);
}

#[test]
fn omni_plot_names_the_bad_line() {
    let dir = out_dir("badcsv");
    let csv = dir.join("bad.csv");
    std::fs::write(&csv, CSV.replace("0.10,0.01", "0.10,abc")).unwrap();
    let (code, err) =
        omni(&["plot", csv.to_str().unwrap(), "-o", dir.join("x.svg").to_str().unwrap()]);
    assert_eq!(code, 2, "{err}");
    assert!(err.contains("bad.csv:3") && err.contains("\"abc\""), "{err}");
    let (code, err) =
        omni(&["plot", "/nonexistent/run.csv", "-o", dir.join("x.svg").to_str().unwrap()]);
    assert_eq!(code, 2, "{err}");
    assert!(err.contains("/nonexistent/run.csv"), "{err}");
    std::fs::write(&csv, "a,b\n1,2\n").unwrap();
    let (code, err) =
        omni(&["plot", csv.to_str().unwrap(), "-o", dir.join("x.svg").to_str().unwrap()]);
    assert_eq!(code, 2, "{err}");
    assert!(err.contains("no column \"t\""), "{err}");
}

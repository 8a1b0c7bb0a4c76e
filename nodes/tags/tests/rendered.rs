//! The detector on rendered frames (issue 15's targets): a grid of ranges (0.5-2.5 m),
//! bearings and incidences (up to 60 deg), with sensor noise and a little blur. Every tag must
//! be found with its id and no other, its centre within 2 cm at 1 m and 4 cm at 2.5 m, its yaw
//! within 2 deg. The table is printed (`--nocapture`); `cargo bench -p omni-tags` gives it for
//! other noise and blur.

use omni_tags::grid::{self, Outcome};
use omni_tags::{DetectorOptions, PinholeCamera, RenderOptions};

#[test]
fn every_tag_on_the_grid_is_found_within_the_bounds() {
    let camera = PinholeCamera::ideal(640, 480, 70f64.to_radians());
    let render = RenderOptions::default();
    assert!(render.noise_sigma > 0.0 && render.blur_sigma_px > 0.0, "the defaults are not clean");
    let mut failures: Vec<Outcome> = Vec::new();
    for seed in [15, 16] {
        let outcomes = grid::run(&camera, 0.16, &render, DetectorOptions::default(), seed).unwrap();
        println!("seed {seed}:\n{}", grid::table(&outcomes));
        failures.extend(outcomes.iter().filter(|o| !o.within_bounds()));
    }
    assert!(failures.is_empty(), "{} frames out of bounds: {failures:#?}", failures.len());
}

#[test]
fn a_distorting_lens_is_undone() {
    // A wide lens's barrel distortion, rendered and undone on the corners.
    let camera = PinholeCamera {
        k1: -0.25,
        k2: 0.06,
        p1: 0.0005,
        p2: -0.0003,
        ..PinholeCamera::ideal(640, 480, 70f64.to_radians())
    };
    let outcomes =
        grid::run(&camera, 0.16, &RenderOptions::default(), DetectorOptions::default(), 3).unwrap();
    println!("{}", grid::table(&outcomes));
    let out: Vec<_> = outcomes.iter().filter(|o| !o.within_bounds()).collect();
    assert!(out.is_empty(), "{} frames out of bounds: {out:#?}", out.len());
}

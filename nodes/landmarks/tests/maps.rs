//! Every shipped landmark map (`configs/maps/*.toml`) loads, with the layout its comments promise.

use std::path::Path;

use omni_landmarks::LandmarkMap;
use omni_mecanum::config::load;

fn maps() -> std::path::PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../configs/maps")
}

#[test]
fn every_shipped_map_loads() {
    let mut names: Vec<String> = std::fs::read_dir(maps())
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .filter(|n| n.ends_with(".toml"))
        .collect();
    names.sort();
    assert_eq!(names, ["arena-8.toml", "closed-loop.toml"]);
    for name in &names {
        let map: LandmarkMap = load(&maps().join(name)).unwrap_or_else(|e| panic!("{e}"));
        assert!(!map.is_empty(), "{name}");
    }
    let closed: LandmarkMap = load(&maps().join("closed-loop.toml")).unwrap();
    assert!((4..=8).contains(&closed.len()), "a few tags: {}", closed.len());
}

#[test]
fn the_arena_has_two_tags_on_each_wall_facing_in() {
    let arena: LandmarkMap = load(&maps().join("arena-8.toml")).unwrap();
    assert_eq!(arena.len(), 8);
    let half = 3.05 / 2.0;
    // Each wall (its inward normal) and how many tags are on it.
    for (normal_deg, on_wall) in [
        (90.0, &|x: f64, y: f64| y == -half && x.abs() < half),
        (180.0, &|x: f64, y: f64| x == half && y.abs() < half),
        (-90.0, &|x: f64, y: f64| y == half && x.abs() < half),
        (0.0, &|x: f64, y: f64| x == -half && y.abs() < half),
    ] as [(f64, &dyn Fn(f64, f64) -> bool); 4]
    {
        let tags: Vec<_> = arena.landmarks().filter(|l| on_wall(l.x_m, l.y_m)).collect();
        assert_eq!(tags.len(), 2, "wall facing {normal_deg} deg");
        for l in tags {
            let facing = f64::to_radians(normal_deg);
            assert!((l.yaw_rad - facing).abs() < 1e-12, "tag {} faces {}", l.id, l.yaw_rad);
            assert_eq!(l.size_m, 0.16);
        }
    }
}

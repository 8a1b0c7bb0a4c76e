//! The measurement model: its Jacobians against finite differences, its inverse, the map file.

use omni_landmarks::{
    CameraMount, Landmark, LandmarkMap, incidence_rad, landmark_from, observe, observe_jacobians,
};
use omni_mecanum::{config, wrap_angle};
use omni_protocol::Pose2;
use proptest::prelude::*;

fn tag(x_m: f64, y_m: f64, yaw_rad: f64) -> Landmark {
    Landmark { id: 1, x_m, y_m, yaw_rad, size_m: 0.16 }
}

fn diff(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [a[0] - b[0], wrap_angle(a[1] - b[1]), wrap_angle(a[2] - b[2])]
}

#[test]
fn a_tag_ahead_facing_the_camera() {
    let mount = CameraMount { x_m: 0.1, y_m: 0.0, yaw_rad: 0.0 };
    let o = observe(Pose2::new(0.0, 0.0, 0.0), mount, &tag(1.1, 0.0, std::f64::consts::PI));
    assert!((o.range_m - 1.0).abs() < 1e-12 && o.bearing_rad.abs() < 1e-12, "{o:?}");
    assert!((o.yaw_rad.abs() - std::f64::consts::PI).abs() < 1e-12);
    let head_on = incidence_rad(Pose2::default(), mount, &tag(1.1, 0.0, std::f64::consts::PI));
    assert!(head_on < 1e-12);
    // Seen from behind: the camera is on the side the tag does not face.
    assert!(incidence_rad(Pose2::default(), mount, &tag(1.1, 0.0, 0.0)) > 3.0);
    // The robot turned left by 90 deg: the tag is now to the camera's right.
    let o = observe(Pose2::new(0.0, 0.0, std::f64::consts::FRAC_PI_2), mount, &tag(1.0, -0.1, 0.0));
    assert!(o.bearing_rad < -1.0, "{o:?}");
}

proptest! {
    #[test]
    fn jacobians_match_finite_differences(
        x in -2.0f64..2.0, y in -2.0f64..2.0, th in -3.1f64..3.1,
        lx in -3.0f64..3.0, ly in -3.0f64..3.0, lyaw in -3.1f64..3.1,
        mx in -0.2f64..0.2, my in -0.2f64..0.2, myaw in -1.0f64..1.0,
    ) {
        let robot = Pose2::new(x, y, th);
        let mount = CameraMount { x_m: mx, y_m: my, yaw_rad: myaw };
        let lm = tag(lx, ly, lyaw);
        let cam = mount.world_pose(robot);
        prop_assume!((lx - cam.x).hypot(ly - cam.y) > 0.2);
        let (h_r, h_l) = observe_jacobians(robot, mount, &lm);
        let z = observe(robot, mount, &lm).as_array();
        let eps = 1e-6;
        for j in 0..3 {
            let mut p = [x, y, th];
            p[j] += eps;
            let zp = observe(Pose2::new(p[0], p[1], p[2]), mount, &lm).as_array();
            let d = diff(zp, z);
            for i in 0..3 {
                prop_assert!((d[i] / eps - h_r[(i, j)]).abs() < 1e-4, "robot ({i},{j})");
            }
        }
        for j in 0..2 {
            let mut l = [lx, ly];
            l[j] += eps;
            let zp = observe(robot, mount, &tag(l[0], l[1], lyaw)).as_array();
            let d = diff(zp, z);
            for i in 0..3 {
                prop_assert!((d[i] / eps - h_l[(i, j)]).abs() < 1e-4, "landmark ({i},{j})");
            }
        }
    }

    #[test]
    fn landmark_from_inverts_observe(
        x in -2.0f64..2.0, y in -2.0f64..2.0, th in -3.1f64..3.1,
        lx in -3.0f64..3.0, ly in -3.0f64..3.0, lyaw in -3.1f64..3.1,
    ) {
        let robot = Pose2::new(x, y, th);
        let mount = CameraMount { x_m: 0.05, y_m: -0.02, yaw_rad: 0.1 };
        let o = observe(robot, mount, &tag(lx, ly, lyaw));
        let (ex, ey, eyaw) = landmark_from(robot, mount, &o);
        prop_assert!((ex - lx).abs() < 1e-9 && (ey - ly).abs() < 1e-9);
        prop_assert!(wrap_angle(eyaw - lyaw).abs() < 1e-9);
    }
}

#[test]
fn the_map_file_round_trips_and_bad_ones_name_the_key() {
    let text = "[[landmark]]\nid = 1\nx_m = 1.5\ny_m = 0.0\nyaw_deg = 180\nsize_m = 0.16\n\n\
                [[landmark]]\nid = 2\nx_m = 0.0\ny_m = 2.5\nyaw_deg = -90\nsize_m = 0.16\n";
    let map: LandmarkMap = config::parse("test.toml", text).unwrap();
    assert_eq!(map.len(), 2);
    let two = map.get(2).unwrap();
    assert!((two.yaw_rad + std::f64::consts::FRAC_PI_2).abs() < 1e-12);
    let again: LandmarkMap = config::parse("again", &map.to_toml()).unwrap();
    assert_eq!(again, map);

    let dup = text.replace("id = 2", "id = 1");
    let err = config::parse::<LandmarkMap>("dup.toml", &dup).unwrap_err().to_string();
    assert!(err.starts_with("dup.toml:9: landmark.1.id: id 1 is already landmark 0's"), "{err}");
    let small = text.replace("size_m = 0.16\n\n", "size_m = 0\n\n");
    let err = config::parse::<LandmarkMap>("small.toml", &small).unwrap_err().to_string();
    assert!(err.contains("landmark.0.size_m: must be > 0"), "{err}");
    let typo = text.replace("yaw_deg = 180", "yaw = 180");
    let err = config::parse::<LandmarkMap>("typo.toml", &typo).unwrap_err().to_string();
    assert!(err.contains("typo.toml:5") && err.contains("yaw"), "{err}");
}

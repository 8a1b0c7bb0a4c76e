//! `configs/maps/*.toml`: the landmarks on the walls.
//!
//! ```toml
//! [[landmark]]
//! id = 1          # the tag's id, unique in the map
//! x_m = 1.5       # the tag's centre in the world frame, metres
//! y_m = 0.0
//! yaw_deg = 180   # the direction the tag faces (its outward normal), degrees
//! size_m = 0.16   # the tag's edge length, metres (for a detector; the model ignores it)
//! ```

use omni_mecanum::config::{Invalid, Validate};
use serde::{Deserialize, Serialize};

/// One landmark (a tag on a wall), in SI units.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Landmark {
    pub id: u32,
    pub x_m: f64,
    pub y_m: f64,
    /// The direction the tag faces, radians.
    pub yaw_rad: f64,
    pub size_m: f64,
}

/// A landmark as written in the file (degrees, as people measure walls).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct LandmarkEntry {
    id: u32,
    x_m: f64,
    y_m: f64,
    yaw_deg: f64,
    size_m: f64,
}

/// The map: landmarks in the order of the file, ids unique.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LandmarkMap {
    #[serde(rename = "landmark", default)]
    entries: Vec<LandmarkEntry>,
}

impl LandmarkMap {
    /// A map of these landmarks (ids must be unique: [`Validate`] says so).
    pub fn new(landmarks: &[Landmark]) -> Self {
        let entries = landmarks
            .iter()
            .map(|l| LandmarkEntry {
                id: l.id,
                x_m: l.x_m,
                y_m: l.y_m,
                yaw_deg: l.yaw_rad.to_degrees(),
                size_m: l.size_m,
            })
            .collect();
        Self { entries }
    }

    /// The landmarks, in the order of the file.
    pub fn landmarks(&self) -> impl Iterator<Item = Landmark> + '_ {
        self.entries.iter().map(|e| Landmark {
            id: e.id,
            x_m: e.x_m,
            y_m: e.y_m,
            yaw_rad: e.yaw_deg.to_radians(),
            size_m: e.size_m,
        })
    }

    /// The landmark with `id`.
    pub fn get(&self, id: u32) -> Option<Landmark> {
        self.landmarks().find(|l| l.id == id)
    }

    pub fn len(&self) -> usize {
        self.entries.len()
    }

    pub fn is_empty(&self) -> bool {
        self.entries.is_empty()
    }

    /// The map as TOML, in the file's format (what `--slam` writes and `--map` loads).
    pub fn to_toml(&self) -> String {
        toml::to_string(self).unwrap_or_default()
    }
}

impl Validate for LandmarkMap {
    fn validate(&self) -> Result<(), Invalid> {
        for (i, e) in self.entries.iter().enumerate() {
            let key = |field: &str| format!("landmark.{i}.{field}");
            for (field, v) in [("x_m", e.x_m), ("y_m", e.y_m), ("yaw_deg", e.yaw_deg)] {
                if !v.is_finite() {
                    return Err(Invalid::new(
                        key(field),
                        format!("must be a finite number, got {v}"),
                    ));
                }
            }
            if !(e.size_m.is_finite() && e.size_m > 0.0) {
                return Err(Invalid::new(key("size_m"), format!("must be > 0, got {}", e.size_m)));
            }
            if let Some(first) = self.entries[..i].iter().position(|o| o.id == e.id) {
                return Err(Invalid::new(
                    key("id"),
                    format!("id {} is already landmark {first}'s: ids must be unique", e.id),
                ));
            }
        }
        Ok(())
    }
}

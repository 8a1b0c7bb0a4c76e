//! Tag families: which detector family a name means, and the tag36h11 bitmaps the renderer
//! draws (from the family's own codes, so the detector decodes what was drawn).

use std::fmt;
use std::str::FromStr;

use crate::tag36h11;

/// A tag family the detector can look for (`omni tags --family`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
pub enum TagFamily {
    /// 36 data bits, minimum Hamming distance 11, 587 ids: the default, and the one rendered.
    #[default]
    Tag36h11,
    Tag25h9,
    Tag16h5,
    TagStandard41h12,
}

impl TagFamily {
    pub const ALL: [TagFamily; 4] =
        [TagFamily::Tag36h11, TagFamily::Tag25h9, TagFamily::Tag16h5, TagFamily::TagStandard41h12];

    /// The name AprilTag uses.
    pub const fn name(self) -> &'static str {
        match self {
            TagFamily::Tag36h11 => "tag36h11",
            TagFamily::Tag25h9 => "tag25h9",
            TagFamily::Tag16h5 => "tag16h5",
            TagFamily::TagStandard41h12 => "tagStandard41h12",
        }
    }
}

impl fmt::Display for TagFamily {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

/// A name that is not one of [`TagFamily::ALL`].
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("unknown tag family {0:?} (known: tag36h11, tag25h9, tag16h5, tagStandard41h12)")]
pub struct UnknownFamily(pub String);

impl FromStr for TagFamily {
    type Err = UnknownFamily;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        TagFamily::ALL.into_iter().find(|f| f.name() == s).ok_or_else(|| UnknownFamily(s.into()))
    }
}

/// Cells across a whole tag36h11 tag: a white ring, the black ring, 6 x 6 data bits.
pub const TOTAL_CELLS: usize = 10;
/// Cells across the black square, the edge a map's `size_m` measures (AprilTag's "tag size").
pub const BLACK_CELLS: usize = 8;

/// One tag36h11 tag as cells, row 0 at the top as printed, `true` where the cell is white.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct TagBitmap {
    pub id: u32,
    pub white: [[bool; TOTAL_CELLS]; TOTAL_CELLS],
}

impl TagBitmap {
    /// The tag36h11 tag `id` (0..587), drawn as `apriltag_to_image` draws it; `None` past the
    /// family's last id.
    pub fn tag36h11(id: u32) -> Option<TagBitmap> {
        let code = *tag36h11::CODES.get(id as usize)?;
        let mut white = [[false; TOTAL_CELLS]; TOTAL_CELLS];
        // The outer ring is white; the ring inside it black; the bits inside that.
        for (r, row) in white.iter_mut().enumerate() {
            for (c, cell) in row.iter_mut().enumerate() {
                *cell = r == 0 || c == 0 || r == TOTAL_CELLS - 1 || c == TOTAL_CELLS - 1;
            }
        }
        let n = tag36h11::BITS_XY.len();
        for (i, &(x, y)) in tag36h11::BITS_XY.iter().enumerate() {
            if code & (1u64 << (n - 1 - i)) != 0 {
                white[usize::from(y) + 1][usize::from(x) + 1] = true;
            }
        }
        Some(TagBitmap { id, white })
    }

    /// The cell at (`column`, `row`) counted from the top left; outside the tag: `None`.
    pub fn cell(&self, column: i64, row: i64) -> Option<bool> {
        let (c, r) = (usize::try_from(column).ok()?, usize::try_from(row).ok()?);
        self.white.get(r)?.get(c).copied()
    }
}

/// How many ids tag36h11 has.
pub const TAG36H11_IDS: u32 = tag36h11::CODES.len() as u32;

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_round_trip_and_unknown_names_are_refused() {
        for f in TagFamily::ALL {
            assert_eq!(f.name().parse::<TagFamily>(), Ok(f));
        }
        let err = "tag36h10".parse::<TagFamily>().unwrap_err();
        assert!(err.to_string().contains("\"tag36h10\""), "{err}");
    }

    #[test]
    fn a_tag_has_a_white_ring_a_black_ring_and_its_code_inside() {
        let t = TagBitmap::tag36h11(0).unwrap();
        for i in 0..TOTAL_CELLS {
            assert!(t.white[0][i] && t.white[9][i] && t.white[i][0] && t.white[i][9]);
        }
        for i in 1..9 {
            assert!(!t.white[1][i] && !t.white[8][i] && !t.white[i][1] && !t.white[i][8]);
        }
        // Read the bits back in the family's order: the code.
        let mut code = 0u64;
        for &(x, y) in &tag36h11::BITS_XY {
            code = code << 1 | u64::from(t.white[usize::from(y) + 1][usize::from(x) + 1]);
        }
        assert_eq!(code, 0xd7e00984b);
        assert_eq!(TAG36H11_IDS, 587);
        assert!(TagBitmap::tag36h11(587).is_none());
        assert_eq!(t.cell(-1, 0), None);
        assert_eq!(t.cell(0, 10), None);
    }
}

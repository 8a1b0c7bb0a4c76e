//! A frame with what the detector found drawn on it (`omni tags --draw DIR`, the README's
//! picture): each tag's black square outlined, green when the map has it, red when not, and
//! its id written beside it. No font files: digits from a 3 x 5 bitmap.

use std::path::Path;

use crate::image::{GrayImage, ImageError};

/// One tag to draw: its id, its corners (pixels), whether the map has it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Outline {
    pub id: u32,
    pub corners_px: [[f64; 2]; 4],
    pub known: bool,
}

/// An RGB picture, row-major, 3 bytes a pixel.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Picture {
    width: u32,
    height: u32,
    rgb: Vec<u8>,
}

const GREEN: [u8; 3] = [40, 220, 60];
const RED: [u8; 3] = [235, 40, 40];

/// Digits 0-9, 3 x 5, one row per `u8` (bit 2 the left column).
const DIGITS: [[u8; 5]; 10] = [
    [7, 5, 5, 5, 7],
    [2, 6, 2, 2, 7],
    [7, 1, 7, 4, 7],
    [7, 1, 7, 1, 7],
    [5, 5, 7, 1, 1],
    [7, 4, 7, 1, 7],
    [7, 4, 7, 5, 7],
    [7, 1, 1, 1, 1],
    [7, 5, 7, 5, 7],
    [7, 5, 7, 1, 7],
];

impl Picture {
    /// `image` in grey, with `outlines` drawn on it.
    pub fn annotate(image: &GrayImage, outlines: &[Outline]) -> Picture {
        let rgb = image.pixels().iter().flat_map(|&v| [v, v, v]).collect();
        let mut p = Picture { width: image.width(), height: image.height(), rgb };
        for o in outlines {
            let colour = if o.known { GREEN } else { RED };
            for k in 0..4 {
                p.line(o.corners_px[k], o.corners_px[(k + 1) % 4], colour);
            }
            // The id above the top-left corner (corner 3), 3 px a bit.
            let [x, y] = o.corners_px[3];
            p.number(o.id, x, y - 20.0, 3, colour);
        }
        p
    }

    fn dot(&mut self, x: i64, y: i64, colour: [u8; 3]) {
        if x >= 0 && y >= 0 && (x as u32) < self.width && (y as u32) < self.height {
            let i = (y as usize * self.width as usize + x as usize) * 3;
            self.rgb[i..i + 3].copy_from_slice(&colour);
        }
    }

    /// Two pixels wide.
    fn line(&mut self, a: [f64; 2], b: [f64; 2], colour: [u8; 3]) {
        let steps = (b[0] - a[0]).abs().max((b[1] - a[1]).abs()).ceil().max(1.0) as usize;
        for i in 0..=steps {
            let t = i as f64 / steps as f64;
            let (x, y) = (a[0] + t * (b[0] - a[0]), a[1] + t * (b[1] - a[1]));
            for (dx, dy) in [(0, 0), (1, 0), (0, 1), (1, 1)] {
                self.dot(x.floor() as i64 + dx, y.floor() as i64 + dy, colour);
            }
        }
    }

    fn number(&mut self, n: u32, x: f64, y: f64, scale: i64, colour: [u8; 3]) {
        let (x0, y0) = (x.round() as i64, y.round() as i64);
        for (k, ch) in n.to_string().bytes().enumerate() {
            let glyph = DIGITS[usize::from(ch - b'0')];
            for (row, bits) in glyph.iter().enumerate() {
                for col in 0..3 {
                    if bits & (4 >> col) != 0 {
                        for sy in 0..scale {
                            for sx in 0..scale {
                                let px = x0 + (k as i64 * 4 + col) * scale + sx;
                                self.dot(px, y0 + row as i64 * scale + sy, colour);
                            }
                        }
                    }
                }
            }
        }
    }

    /// The pixel at (`x`, `y`), RGB.
    pub fn get(&self, x: u32, y: u32) -> [u8; 3] {
        let i = (y as usize * self.width as usize + x as usize) * 3;
        [self.rgb[i], self.rgb[i + 1], self.rgb[i + 2]]
    }

    /// Writes an RGB PNG.
    pub fn write_png(&self, path: &Path) -> Result<(), ImageError> {
        crate::image::write_png(path, self.width, self.height, png::ColorType::Rgb, &self.rgb)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn outlines_and_ids_are_drawn_in_their_colours() {
        let image = GrayImage::filled(100, 80, 128).unwrap();
        let square = [[20.0, 60.0], [60.0, 60.0], [60.0, 30.0], [20.0, 30.0]];
        let p = Picture::annotate(
            &image,
            &[
                Outline { id: 18, corners_px: square, known: true },
                Outline { id: 3, corners_px: square.map(|[x, y]| [x + 30.0, y]), known: false },
            ],
        );
        assert_eq!(p.get(40, 60), GREEN, "the known tag's bottom edge");
        assert_eq!(p.get(80, 30), RED, "the unknown tag's top edge");
        assert_eq!(p.get(5, 5), [128; 3], "elsewhere the frame as it was");
        // "1" of "18": the column x0 + 1 * 3 lit on the first row of the digit.
        assert_eq!(p.get(20 + 3, 10), GREEN);
    }
}

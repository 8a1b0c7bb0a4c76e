//! An 8-bit grey image, and the files it is read from and written to (binary PGM, PNG).

use std::io::BufRead;
use std::path::Path;

use thiserror::Error;

/// The widest and tallest image accepted, pixels: bounds what a header may make us allocate.
pub const MAX_SIDE_PX: u32 = 8192;

/// Row-major, one byte per pixel, no padding.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct GrayImage {
    width: u32,
    height: u32,
    pixels: Vec<u8>,
}

#[derive(Debug, Error)]
pub enum ImageError {
    #[error("{width} x {height} px is not an image size (1 to {MAX_SIDE_PX} px a side)")]
    Size { width: u64, height: u64 },
    #[error("{width} x {height} px needs {expected} bytes of pixels, got {got}")]
    Length { width: u32, height: u32, expected: usize, got: usize },
    #[error("{path}: {source}")]
    Io { path: String, source: std::io::Error },
    #[error("{path}: not a binary 8-bit PGM (P5, maxval 255): {detail}")]
    Pgm { path: String, detail: String },
    #[error("{path}: {detail}")]
    Png { path: String, detail: String },
    #[error("{path}: unknown image type (.png or .pgm)")]
    Extension { path: String },
}

impl GrayImage {
    /// An image of `width` x `height` px, every pixel `value`.
    pub fn filled(width: u32, height: u32, value: u8) -> Result<Self, ImageError> {
        check_size(width.into(), height.into())?;
        Ok(Self { width, height, pixels: vec![value; width as usize * height as usize] })
    }

    /// Pixels as they come from a camera or a message: refused unless they fill the size.
    pub fn from_pixels(width: u32, height: u32, pixels: Vec<u8>) -> Result<Self, ImageError> {
        check_size(width.into(), height.into())?;
        let expected = width as usize * height as usize;
        if pixels.len() != expected {
            return Err(ImageError::Length { width, height, expected, got: pixels.len() });
        }
        Ok(Self { width, height, pixels })
    }

    /// The luma of a camera driver's buffer: `height` rows of `bytes_per_line` bytes each (a
    /// driver may pad its rows), each row `width` pixels of `format` (grey, or YUYV whose every
    /// other byte is the luma). Refused unless the rows fit in `data`.
    pub fn from_rows(
        format: omni_protocol::PixelFormat,
        width: u32,
        height: u32,
        bytes_per_line: usize,
        data: &[u8],
    ) -> Result<Self, ImageError> {
        check_size(width.into(), height.into())?;
        let (w, h) = (width as usize, height as usize);
        let row_bytes = w * format.bytes_per_pixel();
        let stride = bytes_per_line.max(row_bytes);
        // The last row need not be padded.
        let expected = stride * (h - 1) + row_bytes;
        if data.len() < expected {
            return Err(ImageError::Length { width, height, expected, got: data.len() });
        }
        let mut pixels = Vec::with_capacity(w * h);
        for row in data.chunks(stride).take(h) {
            let row = &row[..row_bytes];
            match format {
                omni_protocol::PixelFormat::Gray8 => pixels.extend_from_slice(row),
                omni_protocol::PixelFormat::Yuyv => pixels.extend(row.iter().step_by(2)),
            }
        }
        Ok(Self { width, height, pixels })
    }

    pub fn width(&self) -> u32 {
        self.width
    }

    pub fn height(&self) -> u32 {
        self.height
    }

    pub fn pixels(&self) -> &[u8] {
        &self.pixels
    }

    pub fn pixels_mut(&mut self) -> &mut [u8] {
        &mut self.pixels
    }

    pub fn into_pixels(self) -> Vec<u8> {
        self.pixels
    }

    /// The pixel at column `x`, row `y` (both in range).
    pub fn get(&self, x: u32, y: u32) -> u8 {
        self.pixels[y as usize * self.width as usize + x as usize]
    }

    /// Reads a `.png` (grey, grey+alpha, RGB or RGBA, 8 or 16 bits; colour is turned to grey
    /// with the Rec. 601 weights) or a binary `.pgm`.
    pub fn read(path: &Path) -> Result<Self, ImageError> {
        let name = path.display().to_string();
        let ext = path.extension().and_then(|e| e.to_str()).map(str::to_ascii_lowercase);
        let png = match ext.as_deref() {
            Some("png") => true,
            Some("pgm") => false,
            _ => return Err(ImageError::Extension { path: name }),
        };
        let file = std::fs::File::open(path)
            .map_err(|source| ImageError::Io { path: name.clone(), source })?;
        let reader = std::io::BufReader::new(file);
        if png { read_png(reader, &name) } else { read_pgm(reader, &name) }
    }

    /// Writes a grey 8-bit PNG.
    pub fn write_png(&self, path: &Path) -> Result<(), ImageError> {
        write_png(path, self.width, self.height, png::ColorType::Grayscale, &self.pixels)
    }

    /// Writes a binary PGM (P5).
    pub fn write_pgm(&self, path: &Path) -> Result<(), ImageError> {
        let mut bytes = format!("P5\n{} {}\n255\n", self.width, self.height).into_bytes();
        bytes.extend_from_slice(&self.pixels);
        std::fs::write(path, bytes)
            .map_err(|source| ImageError::Io { path: path.display().to_string(), source })
    }
}

/// Writes 8-bit `data` of `colour` as a PNG, compressed fast (frames are written on the
/// detector's thread by `omni tags --draw`).
pub(crate) fn write_png(
    path: &Path,
    width: u32,
    height: u32,
    colour: png::ColorType,
    data: &[u8],
) -> Result<(), ImageError> {
    let name = path.display().to_string();
    let file = std::fs::File::create(path)
        .map_err(|source| ImageError::Io { path: name.clone(), source })?;
    let mut enc = png::Encoder::new(std::io::BufWriter::new(file), width, height);
    enc.set_color(colour);
    enc.set_depth(png::BitDepth::Eight);
    enc.set_compression(png::Compression::Fast);
    let err = |e: png::EncodingError| ImageError::Png { path: name.clone(), detail: e.to_string() };
    let mut w = enc.write_header().map_err(err)?;
    w.write_image_data(data).map_err(err)?;
    w.finish().map_err(err)
}

fn check_size(width: u64, height: u64) -> Result<(), ImageError> {
    let side = 1..=u64::from(MAX_SIDE_PX);
    if side.contains(&width) && side.contains(&height) {
        Ok(())
    } else {
        Err(ImageError::Size { width, height })
    }
}

fn read_png(reader: impl BufRead + std::io::Seek, path: &str) -> Result<GrayImage, ImageError> {
    let err = |detail: String| ImageError::Png { path: path.into(), detail };
    let mut decoder = png::Decoder::new(reader);
    // Palettes and low bit depths expanded, 16 bits cut to 8: what follows sees 8-bit samples.
    decoder.set_transformations(png::Transformations::EXPAND | png::Transformations::STRIP_16);
    let mut r = decoder.read_info().map_err(|e| err(e.to_string()))?;
    let (width, height) = (r.info().width, r.info().height);
    check_size(width.into(), height.into())?;
    let mut buf = vec![0; r.output_buffer_size().ok_or_else(|| err("image too large".into()))?];
    let info = r.next_frame(&mut buf).map_err(|e| err(e.to_string()))?;
    let channels = info.color_type.samples();
    let data = &buf[..info.buffer_size()];
    let n = width as usize * height as usize;
    if data.len() < n * channels {
        return Err(err(format!("{} bytes of pixels for {width} x {height} px", data.len())));
    }
    let pixels = match info.color_type {
        png::ColorType::Grayscale => data[..n].to_vec(),
        png::ColorType::GrayscaleAlpha => data.chunks_exact(2).take(n).map(|p| p[0]).collect(),
        png::ColorType::Rgb | png::ColorType::Rgba | png::ColorType::Indexed => data
            .chunks_exact(channels)
            .take(n)
            .map(|p| {
                let y = 0.299 * f64::from(p[0]) + 0.587 * f64::from(p[1]) + 0.114 * f64::from(p[2]);
                y.round().clamp(0.0, 255.0) as u8
            })
            .collect(),
    };
    GrayImage::from_pixels(width, height, pixels)
}

fn read_pgm(mut reader: impl BufRead, path: &str) -> Result<GrayImage, ImageError> {
    let err = |detail: &str| ImageError::Pgm { path: path.into(), detail: detail.into() };
    // The header: magic, width, height, maxval, separated by whitespace, `#` comments allowed,
    // then exactly one whitespace byte before the pixels.
    let mut fields = Vec::new();
    let mut token = Vec::new();
    let mut comment = false;
    while fields.len() < 4 {
        let mut byte = [0u8];
        if reader.read(&mut byte).map_err(|e| err(&e.to_string()))? == 0 {
            return Err(err("the header ends early"));
        }
        let b = byte[0];
        if comment {
            comment = b != b'\n';
        } else if b == b'#' && token.is_empty() {
            comment = true;
        } else if b.is_ascii_whitespace() {
            if !token.is_empty() {
                fields.push(String::from_utf8_lossy(&token).into_owned());
                token.clear();
            }
        } else if token.len() < 16 {
            token.push(b);
        } else {
            return Err(err("a header field is too long"));
        }
    }
    if fields[0] != "P5" {
        return Err(err(&format!("magic {:?}", fields[0])));
    }
    let num = |s: &str, what: &str| s.parse::<u64>().map_err(|_| err(&format!("{what} {s:?}")));
    let (width, height) = (num(&fields[1], "width")?, num(&fields[2], "height")?);
    if num(&fields[3], "maxval")? != 255 {
        return Err(err(&format!("maxval {}", fields[3])));
    }
    check_size(width, height)?;
    let mut pixels = vec![0; width as usize * height as usize];
    reader.read_exact(&mut pixels).map_err(|_| err("fewer pixels than the header says"))?;
    GrayImage::from_pixels(width as u32, height as u32, pixels)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sizes_and_lengths_are_checked() {
        assert!(matches!(GrayImage::filled(0, 10, 0), Err(ImageError::Size { .. })));
        assert!(matches!(GrayImage::filled(10, 9000, 0), Err(ImageError::Size { .. })));
        let e = GrayImage::from_pixels(4, 4, vec![0; 15]).unwrap_err();
        assert_eq!(e.to_string(), "4 x 4 px needs 16 bytes of pixels, got 15");
    }

    #[test]
    fn a_drivers_padded_rows_give_their_luma() {
        use omni_protocol::PixelFormat::{Gray8, Yuyv};
        // 3 x 2 grey in rows of 4 bytes; the last row unpadded.
        let grey = [1, 2, 3, 0xEE, 4, 5, 6];
        let img = GrayImage::from_rows(Gray8, 3, 2, 4, &grey).unwrap();
        assert_eq!(img.pixels(), [1, 2, 3, 4, 5, 6]);
        // 2 x 2 YUYV (Y0 U Y1 V) in rows of 6 bytes.
        let yuyv = [10, 128, 11, 128, 0xEE, 0xEE, 12, 128, 13, 128];
        let img = GrayImage::from_rows(Yuyv, 2, 2, 6, &yuyv).unwrap();
        assert_eq!(img.pixels(), [10, 11, 12, 13]);
        // A stride below the row's bytes is the row's bytes (a driver that says 0).
        let img = GrayImage::from_rows(Yuyv, 2, 1, 0, &yuyv[..4]).unwrap();
        assert_eq!(img.pixels(), [10, 11]);
        let e = GrayImage::from_rows(Gray8, 3, 2, 4, &grey[..6]).unwrap_err();
        assert_eq!(e.to_string(), "3 x 2 px needs 7 bytes of pixels, got 6");
        assert!(matches!(
            GrayImage::from_rows(Gray8, 0, 2, 4, &grey),
            Err(ImageError::Size { .. })
        ));
    }

    #[test]
    fn png_and_pgm_round_trip_and_bad_files_say_what_is_wrong() {
        let dir = std::env::temp_dir().join(format!("omni-tags-image-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let pixels: Vec<u8> = (0..6 * 5).map(|i| (i * 8) as u8).collect();
        let img = GrayImage::from_pixels(6, 5, pixels).unwrap();
        img.write_png(&dir.join("a.png")).unwrap();
        img.write_pgm(&dir.join("a.pgm")).unwrap();
        assert_eq!(GrayImage::read(&dir.join("a.png")).unwrap(), img);
        assert_eq!(GrayImage::read(&dir.join("a.pgm")).unwrap(), img);

        std::fs::write(dir.join("short.pgm"), b"P5\n# a comment\n6 5\n255\n\x01\x02").unwrap();
        let e = GrayImage::read(&dir.join("short.pgm")).unwrap_err().to_string();
        assert!(e.contains("short.pgm") && e.contains("fewer pixels"), "{e}");
        std::fs::write(dir.join("huge.pgm"), b"P5 100000 100000 255\n").unwrap();
        let e = GrayImage::read(&dir.join("huge.pgm")).unwrap_err().to_string();
        assert!(e.contains("100000 x 100000"), "{e}");
        std::fs::write(dir.join("text.pgm"), b"P2 2 2 255\n1 2 3 4").unwrap();
        assert!(GrayImage::read(&dir.join("text.pgm")).unwrap_err().to_string().contains("P2"));
        std::fs::write(dir.join("bad.png"), b"not a png").unwrap();
        assert!(matches!(GrayImage::read(&dir.join("bad.png")), Err(ImageError::Png { .. })));
        assert!(matches!(GrayImage::read(&dir.join("a.jpg")), Err(ImageError::Extension { .. })));
        std::fs::remove_dir_all(&dir).ok();
    }
}

//! An 8-bit RGB image with the few 2-D primitives that frames and plots need (lines, filled
//! rectangles and discs, text in the built-in [`super::font`]) and PNG output.

use std::io::BufWriter;
use std::path::Path;

use super::font::{self, ADVANCE, GLYPH_H, GLYPH_W};
use crate::error::{Error, Result};

/// An RGB colour.
pub type Rgb = [u8; 3];

/// A row-major RGB image, 3 bytes per pixel.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Image {
    /// Width, pixels.
    pub width: usize,
    /// Height, pixels.
    pub height: usize,
    /// `[height][width][3]` bytes.
    pub rgb: Vec<u8>,
}

impl Image {
    /// A `width × height` image filled with `color`.
    pub fn new(width: usize, height: usize, color: Rgb) -> Self {
        let mut rgb = Vec::with_capacity(width * height * 3);
        for _ in 0..width * height {
            rgb.extend_from_slice(&color);
        }
        Image { width, height, rgb }
    }

    /// The colour at `(x, y)`; `None` outside the image.
    pub fn get(&self, x: usize, y: usize) -> Option<Rgb> {
        (x < self.width && y < self.height).then(|| {
            let i = 3 * (y * self.width + x);
            [self.rgb[i], self.rgb[i + 1], self.rgb[i + 2]]
        })
    }

    /// Sets one pixel; coordinates outside the image are ignored.
    pub fn put(&mut self, x: i64, y: i64, c: Rgb) {
        if x >= 0 && y >= 0 && (x as usize) < self.width && (y as usize) < self.height {
            let i = 3 * (y as usize * self.width + x as usize);
            self.rgb[i..i + 3].copy_from_slice(&c);
        }
    }

    /// Fills the rectangle `[x, x + w) × [y, y + h)` (clipped).
    pub fn fill_rect(&mut self, x: i64, y: i64, w: i64, h: i64, c: Rgb) {
        for yy in y.max(0)..(y + h).min(self.height as i64) {
            for xx in x.max(0)..(x + w).min(self.width as i64) {
                self.put(xx, yy, c);
            }
        }
    }

    /// A line from `(x0, y0)` to `(x1, y1)` (pixel units), `thickness` pixels wide.
    pub fn line(&mut self, x0: f32, y0: f32, x1: f32, y1: f32, thickness: f32, c: Rgb) {
        if !(x0.is_finite() && y0.is_finite() && x1.is_finite() && y1.is_finite()) {
            return;
        }
        let len = (x1 - x0).hypot(y1 - y0);
        // guard against absurd lengths from points projected near the camera plane
        let n = (len.min(1e4) * 2.0).ceil().max(1.0) as usize;
        let r = (0.5 * thickness).max(0.5);
        for k in 0..=n {
            let t = k as f32 / n as f32;
            let (x, y) = (x0 + (x1 - x0) * t, y0 + (y1 - y0) * t);
            if thickness <= 1.0 {
                self.put(x.floor() as i64, y.floor() as i64, c);
            } else {
                self.disc(x, y, r, c);
            }
        }
    }

    /// A filled disc of radius `r` around `(cx, cy)`.
    pub fn disc(&mut self, cx: f32, cy: f32, r: f32, c: Rgb) {
        let (x0, x1) = ((cx - r).floor() as i64, (cx + r).ceil() as i64);
        let (y0, y1) = ((cy - r).floor() as i64, (cy + r).ceil() as i64);
        for y in y0..=y1 {
            for x in x0..=x1 {
                let (dx, dy) = (x as f32 + 0.5 - cx, y as f32 + 0.5 - cy);
                if dx * dx + dy * dy <= r * r {
                    self.put(x, y, c);
                }
            }
        }
    }

    /// An arrow from `(x0, y0)` to `(x1, y1)` with a head of `head` pixels.
    #[allow(clippy::too_many_arguments)] // two points, two sizes and a colour: a drawing primitive
    pub fn arrow(&mut self, x0: f32, y0: f32, x1: f32, y1: f32, thickness: f32, head: f32, c: Rgb) {
        self.line(x0, y0, x1, y1, thickness, c);
        let (dx, dy) = (x1 - x0, y1 - y0);
        let len = dx.hypot(dy);
        if len < 1e-3 {
            return;
        }
        let (ux, uy) = (dx / len, dy / len);
        let h = head.min(0.5 * len);
        for s in [-1.0f32, 1.0] {
            // head strokes at ±30° from the shaft
            let (cs, sn) = (0.866f32, 0.5 * s);
            let (bx, by) = (-(ux * cs - uy * sn), -(uy * cs + ux * sn));
            self.line(x1, y1, x1 + bx * h, y1 + by * h, thickness, c);
        }
    }

    /// `text` with its top-left corner at `(x, y)`, each font pixel drawn as `scale × scale`.
    pub fn text(&mut self, x: i64, y: i64, text: &str, scale: usize, c: Rgb) {
        let s = scale.max(1) as i64;
        for (i, ch) in text.chars().enumerate() {
            let g = font::glyph(ch);
            let gx = x + (i * ADVANCE) as i64 * s;
            for (r, bits) in g.iter().enumerate().take(GLYPH_H) {
                for col in 0..GLYPH_W {
                    if bits >> (GLYPH_W - 1 - col) & 1 == 1 {
                        self.fill_rect(gx + col as i64 * s, y + r as i64 * s, s, s, c);
                    }
                }
            }
        }
    }

    /// `text` drawn rotated 90° counter-clockwise (reading bottom to top), its left end at
    /// `(x, y)` being the bottom-left corner. For vertical axis labels.
    pub fn text_vertical(&mut self, x: i64, y: i64, text: &str, c: Rgb) {
        for (i, ch) in text.chars().enumerate() {
            let g = font::glyph(ch);
            let gy = y - (i * ADVANCE) as i64;
            for (r, bits) in g.iter().enumerate() {
                for col in 0..GLYPH_W {
                    if bits >> (GLYPH_W - 1 - col) & 1 == 1 {
                        self.put(x + r as i64, gy - col as i64, c);
                    }
                }
            }
        }
    }

    /// Copies `src` with its top-left corner at `(x, y)` (clipped).
    pub fn blit(&mut self, src: &Image, x: i64, y: i64) {
        for sy in 0..src.height {
            for sx in 0..src.width {
                if let Some(c) = src.get(sx, sy) {
                    self.put(x + sx as i64, y + sy as i64, c);
                }
            }
        }
    }

    /// PNG bytes (8-bit RGB, default compression).
    pub fn png_bytes(&self) -> Result<Vec<u8>> {
        let mut out = Vec::new();
        {
            let err = |e: png::EncodingError| Error::invalid("Image::png_bytes", e.to_string());
            let mut enc = png::Encoder::new(&mut out, self.width as u32, self.height as u32);
            enc.set_color(png::ColorType::Rgb);
            enc.set_depth(png::BitDepth::Eight);
            let mut w = enc.write_header().map_err(err)?;
            w.write_image_data(&self.rgb).map_err(err)?;
            w.finish().map_err(err)?;
        }
        Ok(out)
    }

    /// Writes the image as a PNG file.
    pub fn save_png(&self, path: impl AsRef<Path>) -> Result<()> {
        let path = path.as_ref();
        let bytes = self.png_bytes()?;
        let f = std::fs::File::create(path).map_err(|e| Error::io(path, e))?;
        let mut w = BufWriter::new(f);
        std::io::Write::write_all(&mut w, &bytes).map_err(|e| Error::io(path, e))?;
        std::io::Write::flush(&mut w).map_err(|e| Error::io(path, e))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn text_draws_ink_and_png_decodes() {
        let mut im = Image::new(40, 12, [255; 3]);
        im.text(1, 1, "Ab1", 1, [0; 3]);
        assert!(im.rgb.contains(&0));
        let bytes = im.png_bytes().unwrap();
        let dec = png::Decoder::new(std::io::Cursor::new(bytes));
        let reader = dec.read_info().unwrap();
        assert_eq!((reader.info().width, reader.info().height), (40, 12));
    }
}

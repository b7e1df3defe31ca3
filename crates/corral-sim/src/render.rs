//! A minimal software rasterizer for the side-view cameras: filled capsules (thick segments),
//! discs and axis-aligned boxes on an RGB8 canvas, then PNG encoding.
//!
//! No anti-aliasing: frames are tiny (96 × 96 by default) and meant for learning, where crisp
//! edges are as good as smooth ones. Drawing touches only each shape's bounding box.

use corral_wire::record::{CameraImage, ImageEncoding};

use crate::SimError;

/// Default frame size, pixels.
pub(crate) const DEFAULT_SIZE: u32 = 96;

/// An RGB colour.
pub(crate) type Rgb = [u8; 3];

/// An RGB8 image with a world → pixel mapping: world `(x, y)` in metres, `y` up; pixel rows
/// go down.
#[derive(Debug, Clone)]
pub(crate) struct Canvas {
    width: u32,
    height: u32,
    pixels: Vec<u8>,
    /// Pixels per metre.
    scale: f64,
    /// World point at the image centre, metres.
    centre: [f64; 2],
}

impl Canvas {
    /// A canvas filled with `background`, showing `scale` px/m around world point `centre`.
    pub(crate) fn new(
        width: u32,
        height: u32,
        background: Rgb,
        scale: f64,
        centre: [f64; 2],
    ) -> Self {
        let n = width as usize * height as usize;
        let mut pixels = Vec::with_capacity(n * 3);
        for _ in 0..n {
            pixels.extend_from_slice(&background);
        }
        Self {
            width,
            height,
            pixels,
            scale,
            centre,
        }
    }

    /// World point → pixel coordinates (continuous; pixel `(i, j)` covers `[i, i+1) × [j, j+1)`).
    fn to_px(&self, p: [f64; 2]) -> [f64; 2] {
        [
            f64::from(self.width) / 2.0 + (p[0] - self.centre[0]) * self.scale,
            f64::from(self.height) / 2.0 - (p[1] - self.centre[1]) * self.scale,
        ]
    }

    /// Pixel index range covering `[lo, hi]` (continuous coordinates), clipped to `0..len`.
    fn span(lo: f64, hi: f64, len: u32) -> std::ops::Range<u32> {
        if !(lo.is_finite() && hi.is_finite()) {
            return 0..0;
        }
        let start = lo.floor().max(0.0).min(f64::from(len)) as u32;
        let end = (hi.ceil() + 1.0).max(0.0).min(f64::from(len)) as u32;
        start..end
    }

    fn put(&mut self, x: u32, y: u32, c: Rgb) {
        let i = (y as usize * self.width as usize + x as usize) * 3;
        if let Some(px) = self.pixels.get_mut(i..i + 3) {
            px.copy_from_slice(&c);
        }
    }

    /// A thick segment from `a` to `b` (world, metres) with round caps of `radius` metres.
    pub(crate) fn capsule(&mut self, a: [f64; 2], b: [f64; 2], radius: f64, c: Rgb) {
        let pa = self.to_px(a);
        let pb = self.to_px(b);
        let r = radius * self.scale;
        let xs = Self::span(pa[0].min(pb[0]) - r, pa[0].max(pb[0]) + r, self.width);
        let ys = Self::span(pa[1].min(pb[1]) - r, pa[1].max(pb[1]) + r, self.height);
        let d = [pb[0] - pa[0], pb[1] - pa[1]];
        let len2 = d[0] * d[0] + d[1] * d[1];
        let r2 = r * r;
        for y in ys {
            let py = f64::from(y) + 0.5;
            for x in xs.clone() {
                let px = f64::from(x) + 0.5;
                let w = [px - pa[0], py - pa[1]];
                let t = if len2 > 0.0 {
                    ((w[0] * d[0] + w[1] * d[1]) / len2).clamp(0.0, 1.0)
                } else {
                    0.0
                };
                let e = [w[0] - t * d[0], w[1] - t * d[1]];
                if e[0] * e[0] + e[1] * e[1] <= r2 {
                    self.put(x, y, c);
                }
            }
        }
    }

    /// A filled disc at `centre` (world) of `radius` metres.
    pub(crate) fn disc(&mut self, centre: [f64; 2], radius: f64, c: Rgb) {
        self.capsule(centre, centre, radius, c);
    }

    /// A filled box between world corners `a` and `b`.
    pub(crate) fn rect(&mut self, a: [f64; 2], b: [f64; 2], c: Rgb) {
        let pa = self.to_px(a);
        let pb = self.to_px(b);
        let (x0, x1) = (pa[0].min(pb[0]), pa[0].max(pb[0]));
        let (y0, y1) = (pa[1].min(pb[1]), pa[1].max(pb[1]));
        for y in Self::span(y0, y1, self.height) {
            let py = f64::from(y) + 0.5;
            if py < y0 || py > y1 {
                continue;
            }
            for x in Self::span(x0, x1, self.width) {
                let px = f64::from(x) + 0.5;
                if px >= x0 && px <= x1 {
                    self.put(x, y, c);
                }
            }
        }
    }

    /// The raw pixel at `(x, y)`, for tests.
    #[cfg(test)]
    pub(crate) fn pixel(&self, x: u32, y: u32) -> Option<Rgb> {
        let i = (y as usize * self.width as usize + x as usize) * 3;
        let px = self.pixels.get(i..i + 3)?;
        Some([px[0], px[1], px[2]])
    }

    /// Encodes the canvas as an 8-bit RGB PNG (fast deflate: frames are encoded every step).
    pub(crate) fn into_image(self, camera: &str) -> Result<CameraImage, SimError> {
        let mut data = Vec::with_capacity(self.pixels.len() / 4);
        {
            let mut encoder = png::Encoder::new(&mut data, self.width, self.height);
            encoder.set_color(png::ColorType::Rgb);
            encoder.set_depth(png::BitDepth::Eight);
            encoder.set_compression(png::Compression::Fast);
            let mut writer = encoder.write_header()?;
            writer.write_image_data(&self.pixels)?;
            writer.finish()?;
        }
        Ok(CameraImage {
            camera: camera.to_owned(),
            width: self.width,
            height: self.height,
            encoding: ImageEncoding::PngRgb8,
            data,
        })
    }
}

/// Decodes a PNG frame back to `(width, height, rgb bytes)`, for tests.
#[cfg(test)]
pub(crate) fn decode_png(data: &[u8]) -> (u32, u32, Vec<u8>) {
    let decoder = png::Decoder::new(std::io::Cursor::new(data));
    let mut reader = decoder.read_info().unwrap();
    let mut buf = vec![0; reader.output_buffer_size().unwrap()];
    let info = reader.next_frame(&mut buf).unwrap();
    assert_eq!(info.color_type, png::ColorType::Rgb);
    assert_eq!(info.bit_depth, png::BitDepth::Eight);
    buf.truncate(info.buffer_size());
    (info.width, info.height, buf)
}

#[cfg(test)]
mod tests {
    use super::*;

    const BG: Rgb = [10, 20, 30];
    const RED: Rgb = [200, 0, 0];

    #[test]
    fn shapes_land_where_the_mapping_says() {
        // 10 px/m, world origin at the centre of a 40 × 20 image.
        let mut c = Canvas::new(40, 20, BG, 10.0, [0.0, 0.0]);
        c.capsule([0.0, 0.0], [1.0, 0.0], 0.1, RED);
        // The segment runs from pixel (20, 10) to (30, 10).
        assert_eq!(c.pixel(25, 10), Some(RED));
        assert_eq!(c.pixel(25, 13), Some(BG));
        assert_eq!(c.pixel(10, 10), Some(BG));
        c.disc([0.0, 0.5], 0.1, RED);
        // y up: world y = 0.5 is 5 px above the centre row.
        assert_eq!(c.pixel(20, 4), Some(RED));
        c.rect([-1.5, -0.5], [-1.0, 0.5], RED);
        assert_eq!(c.pixel(7, 10), Some(RED));
        assert_eq!(c.pixel(3, 10), Some(BG));
    }

    #[test]
    fn off_canvas_and_non_finite_shapes_are_clipped_not_panics() {
        let mut c = Canvas::new(8, 8, BG, 10.0, [0.0, 0.0]);
        c.capsule([-100.0, -100.0], [100.0, 100.0], 0.1, RED);
        c.disc([f64::NAN, 0.0], 1.0, RED);
        c.rect([f64::INFINITY, 0.0], [0.0, 1.0], RED);
        c.disc([1e12, 1e12], 1.0, RED);
        let image = c.into_image("front").unwrap();
        let (w, h, rgb) = decode_png(&image.data);
        assert_eq!((w, h, rgb.len()), (8, 8, 8 * 8 * 3));
    }
}

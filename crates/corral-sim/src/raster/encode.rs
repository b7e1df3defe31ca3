//! Lossless encoding of rendered frames into the wire's [`CameraImage`].
//!
//! * Colour: [`ImageEncoding::PngRgb8`], 8-bit RGB PNG.
//! * Depth: [`ImageEncoding::PngDepthMm16`], 16-bit grayscale PNG of the depth in millimetres
//!   (rounded), `0` where nothing was hit, saturating at 65535 (65.535 m); a hit closer than
//!   0.5 mm is stored as 1 so that it is not mistaken for "no return".
//!
//! The default [`PngSettings`] is the fastest setting of the `png` crate that still compresses
//! typical frames several-fold (see [`PngSettings::default`]).

use corral_wire::record::{CameraImage, ImageEncoding};

use super::rasterizer::Frame;
use crate::SimError;

/// PNG compression settings: DEFLATE mode and row filter.
#[derive(Debug, Clone, Copy)]
pub struct PngSettings {
    /// DEFLATE mode.
    pub deflate: png::DeflateCompression,
    /// Row filter applied before DEFLATE.
    pub filter: png::Filter,
}

impl Default for PngSettings {
    /// `FdeflateUltraFast` with the `Sub` filter: the fastest setting that still compresses
    /// well. On a 96 × 96 frame of the table-top arm scene (the `raster_speed` measurement, quiet
    /// machine) it took about 7 µs and 2.6 kB for colour (uncompressed: 4 µs, 27.8 kB; `Paeth`
    /// or `Adaptive`: 1.7 kB at 11–15 µs; zlib levels: 1.3–1.9 kB at 115–280 µs) and about
    /// 18 µs and 1.5 kB for depth, where `Up` (what `png::Compression::Fastest` selects) leaves
    /// 9 kB.
    fn default() -> Self {
        Self {
            deflate: png::DeflateCompression::FdeflateUltraFast,
            filter: png::Filter::Sub,
        }
    }
}

/// Depth in metres → the millimetres of [`ImageEncoding::PngDepthMm16`]: `0` for no return (not
/// finite or not positive), at least 1 for a hit, saturating at 65535.
pub fn depth_to_mm(depth_m: f32) -> u16 {
    // Rounds half up, clamped to 1..=65535 in floating point; branch-free so that it
    // vectorises.
    let mm = (depth_m * 1000.0 + 0.5).clamp(1.0, 65535.0);
    let hit = depth_m > 0.0 && depth_m < f32::INFINITY;
    if hit { mm as u16 } else { 0 }
}

/// Encodes frames, reusing its scratch buffer between calls.
#[derive(Debug, Default)]
pub struct FrameEncoder {
    /// Compression settings.
    pub settings: PngSettings,
    scratch: Vec<u8>,
}

impl FrameEncoder {
    /// An encoder with the given settings.
    pub fn new(settings: PngSettings) -> Self {
        Self {
            settings,
            scratch: Vec::new(),
        }
    }

    /// The frame's colour as an RGB8 PNG for camera `camera`.
    pub fn rgb(&mut self, frame: &Frame, camera: &str) -> Result<CameraImage, SimError> {
        let expected = frame.width as usize * frame.height as usize * 3;
        if frame.rgb.len() != expected {
            return Err(SimError::InvalidFrame {
                reason: format!(
                    "{} colour bytes for {} × {} pixels",
                    frame.rgb.len(),
                    frame.width,
                    frame.height
                ),
            });
        }
        let data = self.png(
            frame.width,
            frame.height,
            png::ColorType::Rgb,
            png::BitDepth::Eight,
            &frame.rgb,
        )?;
        Ok(CameraImage {
            camera: camera.to_owned(),
            width: frame.width,
            height: frame.height,
            encoding: ImageEncoding::PngRgb8,
            data,
        })
    }

    /// The frame's depth as a 16-bit millimetre PNG for camera `camera`. Errors if the frame was
    /// rendered without depth.
    pub fn depth_mm(&mut self, frame: &Frame, camera: &str) -> Result<CameraImage, SimError> {
        let expected = frame.width as usize * frame.height as usize;
        if frame.depth_m.len() != expected {
            return Err(SimError::InvalidFrame {
                reason: format!(
                    "{} depth values for {} × {} pixels (rendered without depth?)",
                    frame.depth_m.len(),
                    frame.width,
                    frame.height
                ),
            });
        }
        let mut samples = std::mem::take(&mut self.scratch);
        samples.clear();
        samples.resize(2 * expected, 0);
        for (out, &d) in samples.chunks_exact_mut(2).zip(&frame.depth_m) {
            // PNG stores 16-bit samples big-endian.
            out.copy_from_slice(&depth_to_mm(d).to_be_bytes());
        }
        let data = self.png(
            frame.width,
            frame.height,
            png::ColorType::Grayscale,
            png::BitDepth::Sixteen,
            &samples,
        );
        self.scratch = samples;
        Ok(CameraImage {
            camera: camera.to_owned(),
            width: frame.width,
            height: frame.height,
            encoding: ImageEncoding::PngDepthMm16,
            data: data?,
        })
    }

    fn png(
        &self,
        width: u32,
        height: u32,
        color: png::ColorType,
        depth: png::BitDepth,
        samples: &[u8],
    ) -> Result<Vec<u8>, SimError> {
        let mut data = Vec::with_capacity(samples.len() / 4 + 128);
        let mut encoder = png::Encoder::new(&mut data, width, height);
        encoder.set_color(color);
        encoder.set_depth(depth);
        encoder.set_deflate_compression(self.settings.deflate);
        encoder.set_filter(self.settings.filter);
        let mut writer = encoder.write_header()?;
        writer.write_image_data(samples)?;
        writer.finish()?;
        Ok(data)
    }
}

/// Decoders for the tests: PNG bytes → `(width, height, colour type, bit depth, samples)`.
#[cfg(test)]
pub(crate) fn decode_png(data: &[u8]) -> (u32, u32, png::ColorType, png::BitDepth, Vec<u8>) {
    let decoder = png::Decoder::new(std::io::Cursor::new(data));
    let mut reader = decoder.read_info().unwrap();
    let mut buf = vec![0; reader.output_buffer_size().unwrap()];
    let info = reader.next_frame(&mut buf).unwrap();
    buf.truncate(info.buffer_size());
    (
        info.width,
        info.height,
        info.color_type,
        info.bit_depth,
        buf,
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A frame with gradients, noise-like texture and misses, so that filters and DEFLATE have
    /// something to do.
    fn test_frame(width: u32, height: u32) -> Frame {
        let n = (width * height) as usize;
        let mut rgb = Vec::with_capacity(3 * n);
        let mut depth_m = Vec::with_capacity(n);
        for i in 0..n {
            let (x, y) = ((i as u32 % width) as f32, (i as u32 / width) as f32);
            rgb.extend([
                (x * 3.0) as u8,
                (y * 5.0) as u8,
                ((i * 2_654_435_761) >> 24) as u8,
            ]);
            depth_m.push(match i % 7 {
                0 => f32::INFINITY,
                1 => 70.0,
                2 => 0.0001,
                _ => 0.3 + 0.01 * x + 0.002 * y,
            });
        }
        Frame {
            width,
            height,
            rgb,
            depth_m,
        }
    }

    #[test]
    fn colour_round_trips_exactly_with_every_setting() {
        let frame = test_frame(64, 48);
        let settings = [
            PngSettings::default(),
            PngSettings {
                deflate: png::DeflateCompression::NoCompression,
                filter: png::Filter::NoFilter,
            },
            PngSettings {
                deflate: png::DeflateCompression::Level(6),
                filter: png::Filter::Adaptive,
            },
        ];
        for s in settings {
            let image = FrameEncoder::new(s).rgb(&frame, "front").unwrap();
            assert_eq!(image.encoding, ImageEncoding::PngRgb8);
            assert_eq!((image.width, image.height), (64, 48));
            assert_eq!(image.camera, "front");
            let (w, h, color, depth, bytes) = decode_png(&image.data);
            assert_eq!((w, h), (64, 48));
            assert_eq!((color, depth), (png::ColorType::Rgb, png::BitDepth::Eight));
            assert_eq!(bytes, frame.rgb, "{s:?}");
        }
    }

    #[test]
    fn depth_round_trips_in_millimetres() {
        let frame = test_frame(64, 48);
        let mut encoder = FrameEncoder::default();
        let image = encoder.depth_mm(&frame, "wrist").unwrap();
        assert_eq!(image.encoding, ImageEncoding::PngDepthMm16);
        let (w, h, color, depth, bytes) = decode_png(&image.data);
        assert_eq!((w, h), (64, 48));
        assert_eq!(
            (color, depth),
            (png::ColorType::Grayscale, png::BitDepth::Sixteen)
        );
        let mm: Vec<u16> = bytes
            .chunks_exact(2)
            .map(|b| u16::from_be_bytes([b[0], b[1]]))
            .collect();
        let expected: Vec<u16> = frame.depth_m.iter().map(|&d| depth_to_mm(d)).collect();
        assert_eq!(mm, expected);
        // Spot checks of the mapping.
        assert_eq!(mm[0], 0, "no return");
        assert_eq!(mm[1], 65535, "saturated");
        assert_eq!(mm[2], 1, "a hit is never 0");
        assert_eq!(mm[3], 330, "0.3 m + 3 cm");
        // The scratch buffer is reused: a second frame encodes the same.
        let again = encoder.depth_mm(&frame, "wrist").unwrap();
        assert_eq!(again.data, image.data);
    }

    #[test]
    fn depth_to_mm_edges() {
        assert_eq!(depth_to_mm(f32::INFINITY), 0);
        assert_eq!(depth_to_mm(f32::NAN), 0);
        assert_eq!(depth_to_mm(-1.0), 0);
        assert_eq!(depth_to_mm(0.0), 0);
        assert_eq!(depth_to_mm(1e-7), 1);
        assert_eq!(depth_to_mm(1.2344), 1234);
        assert_eq!(depth_to_mm(1.2346), 1235);
        assert_eq!(depth_to_mm(65.535), 65535);
        assert_eq!(depth_to_mm(1e9), 65535);
    }

    #[test]
    fn mismatched_frames_are_errors() {
        let mut frame = test_frame(8, 8);
        frame.depth_m.clear();
        let mut encoder = FrameEncoder::default();
        let err = encoder.depth_mm(&frame, "front").unwrap_err();
        assert!(matches!(err, SimError::InvalidFrame { .. }), "{err}");
        frame.rgb.pop();
        let err = encoder.rgb(&frame, "front").unwrap_err();
        assert!(matches!(err, SimError::InvalidFrame { .. }), "{err}");
    }
}

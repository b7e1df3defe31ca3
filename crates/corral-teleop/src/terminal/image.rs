//! A camera frame as truecolor half-blocks: each cell shows two pixels stacked, `▀` with the
//! upper pixel as foreground and the lower as background, so a cell of a ~1:2 terminal font is
//! two square pixels. Only 24-bit colour escape codes are needed (works over SSH, in tmux).

use ratatui::buffer::Buffer;
use ratatui::layout::Rect;
use ratatui::style::Color;
use ratatui::widgets::Widget;

/// An RGB8 image (row-major, 3 bytes a pixel) scaled to fit its area, aspect ratio kept,
/// centred. Downscaling averages each cell's source box; upscaling repeats pixels.
#[derive(Debug, Clone, Copy)]
pub struct HalfBlocks<'a> {
    width: u32,
    height: u32,
    rgb: &'a [u8],
}

impl<'a> HalfBlocks<'a> {
    /// `None` if `rgb` is not `width × height × 3` bytes or the image is empty.
    pub fn new(width: u32, height: u32, rgb: &'a [u8]) -> Option<HalfBlocks<'a>> {
        let expected = (width as usize)
            .checked_mul(height as usize)?
            .checked_mul(3)?;
        (width > 0 && height > 0 && rgb.len() == expected).then_some(HalfBlocks {
            width,
            height,
            rgb,
        })
    }

    /// Size of the scaled image in (columns, pixel rows) for an area of `cols × rows` cells.
    fn fit(&self, cols: u16, rows: u16) -> (u32, u32) {
        let (tw, th) = (f64::from(cols), f64::from(rows) * 2.0);
        let scale = (tw / f64::from(self.width)).min(th / f64::from(self.height));
        let w = ((f64::from(self.width) * scale).floor() as u32).clamp(1, u32::from(cols));
        let h = ((f64::from(self.height) * scale).floor() as u32).clamp(1, u32::from(rows) * 2);
        (w, h)
    }

    /// Mean colour of the source box under output pixel `(x, y)` of an `out_w × out_h` image.
    fn sample(&self, x: u32, y: u32, out_w: u32, out_h: u32) -> Color {
        let span = |i: u32, out: u32, src: u32| {
            let lo = (u64::from(i) * u64::from(src) / u64::from(out)) as u32;
            let hi = (u64::from(i + 1) * u64::from(src)).div_ceil(u64::from(out)) as u32;
            (lo.min(src - 1), hi.clamp(lo + 1, src))
        };
        let (x0, x1) = span(x, out_w, self.width);
        let (y0, y1) = span(y, out_h, self.height);
        let mut sum = [0u64; 3];
        for sy in y0..y1 {
            let row = sy as usize * self.width as usize;
            for sx in x0..x1 {
                let p = (row + sx as usize) * 3;
                for (c, s) in sum.iter_mut().enumerate() {
                    *s += u64::from(self.rgb[p + c]);
                }
            }
        }
        let n = u64::from((x1 - x0) * (y1 - y0));
        let [r, g, b] = sum.map(|s| ((s + n / 2) / n) as u8);
        Color::Rgb(r, g, b)
    }
}

impl Widget for HalfBlocks<'_> {
    fn render(self, area: Rect, buf: &mut Buffer) {
        if area.width == 0 || area.height == 0 {
            return;
        }
        let (w, h) = self.fit(area.width, area.height);
        let cols = w as u16;
        let rows = h.div_ceil(2) as u16;
        let left = area.x + (area.width - cols) / 2;
        let top = area.y + (area.height - rows) / 2;
        for cy in 0..rows {
            for cx in 0..cols {
                let (px, py) = (u32::from(cx), u32::from(cy) * 2);
                let upper = self.sample(px, py, w, h);
                // An odd last row leaves the lower half to the terminal's background.
                let lower = if py + 1 < h {
                    self.sample(px, py + 1, w, h)
                } else {
                    Color::Reset
                };
                if let Some(cell) = buf.cell_mut((left + cx, top + cy)) {
                    cell.set_symbol("▀").set_fg(upper).set_bg(lower);
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const RED: [u8; 3] = [255, 0, 0];
    const GREEN: [u8; 3] = [0, 255, 0];
    const BLUE: [u8; 3] = [0, 0, 255];
    const WHITE: [u8; 3] = [255, 255, 255];

    fn image(pixels: &[[u8; 3]]) -> Vec<u8> {
        pixels.iter().flatten().copied().collect()
    }

    fn rgb(p: [u8; 3]) -> Color {
        Color::Rgb(p[0], p[1], p[2])
    }

    #[test]
    fn a_2x2_image_is_two_cells_upper_fg_lower_bg() {
        // Row 0: red, green; row 1: blue, white.
        let px = image(&[RED, GREEN, BLUE, WHITE]);
        let mut buf = Buffer::empty(Rect::new(0, 0, 2, 1));
        HalfBlocks::new(2, 2, &px)
            .unwrap()
            .render(buf.area, &mut buf);
        let c0 = &buf[(0, 0)];
        let c1 = &buf[(1, 0)];
        assert_eq!(c0.symbol(), "▀");
        assert_eq!((c0.fg, c0.bg), (rgb(RED), rgb(BLUE)));
        assert_eq!((c1.fg, c1.bg), (rgb(GREEN), rgb(WHITE)));
    }

    #[test]
    fn upscaling_repeats_pixels_and_keeps_the_aspect_ratio_centred() {
        let px = image(&[RED, GREEN, BLUE, WHITE]);
        // 10 × 2 cells = 10 × 4 pixels: the 2×2 image becomes 4×4, centred in columns 3..7.
        let mut buf = Buffer::empty(Rect::new(0, 0, 10, 2));
        HalfBlocks::new(2, 2, &px)
            .unwrap()
            .render(buf.area, &mut buf);
        assert_eq!(buf[(2, 0)].symbol(), " ", "left margin untouched");
        assert_eq!(buf[(7, 0)].symbol(), " ", "right margin untouched");
        for x in 3..5 {
            assert_eq!((buf[(x, 0)].fg, buf[(x, 0)].bg), (rgb(RED), rgb(RED)));
            assert_eq!((buf[(x, 1)].fg, buf[(x, 1)].bg), (rgb(BLUE), rgb(BLUE)));
        }
        for x in 5..7 {
            assert_eq!((buf[(x, 0)].fg, buf[(x, 0)].bg), (rgb(GREEN), rgb(GREEN)));
            assert_eq!((buf[(x, 1)].fg, buf[(x, 1)].bg), (rgb(WHITE), rgb(WHITE)));
        }
    }

    #[test]
    fn downscaling_averages_the_source_box() {
        // 4×4: left half black, right half white → one cell of 2 columns: black | white,
        // and a 2×2 of alternating black/white averages to mid grey.
        let mut px = Vec::new();
        for _ in 0..4 {
            px.extend(image(&[[0; 3], [0; 3], WHITE, WHITE]));
        }
        let mut buf = Buffer::empty(Rect::new(0, 0, 2, 1));
        HalfBlocks::new(4, 4, &px)
            .unwrap()
            .render(buf.area, &mut buf);
        assert_eq!(buf[(0, 0)].fg, Color::Rgb(0, 0, 0));
        assert_eq!(buf[(1, 0)].bg, rgb(WHITE));
        let checker = image(&[[0; 3], WHITE, WHITE, [0; 3]]);
        let mut one = Buffer::empty(Rect::new(0, 0, 1, 1));
        // One cell holds two pixel rows: the 2×2 is scaled to 1×1 and the lower half is empty.
        HalfBlocks::new(2, 2, &checker)
            .unwrap()
            .render(one.area, &mut one);
        assert_eq!(one[(0, 0)].fg, Color::Rgb(128, 128, 128));
        assert_eq!(one[(0, 0)].bg, Color::Reset);
    }

    #[test]
    fn wrong_sizes_are_refused() {
        assert!(HalfBlocks::new(2, 2, &[0; 11]).is_none());
        assert!(HalfBlocks::new(0, 2, &[]).is_none());
    }
}

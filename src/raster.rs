//! The one raster module for every PNG we draw (contact sheets, navigation maps, loss plots): a
//! canvas over an RGB image with a clip rectangle, filled and outlined rectangles, lines of any
//! width, discs, rings, alpha blending and a 5 x 7 bitmap font, so that no picture needs a font
//! file or a drawing crate.

use bevy::math::Vec2;
use image::{Rgb, RgbImage};

/// An sRGB colour.
pub type Color = [u8; 3];

/// 5 x 7 glyphs, one row per byte (bit 4 is the leftmost column). Lower case draws as upper case;
/// anything else as '?'.
fn glyph(c: char) -> [u8; 7] {
    match c.to_ascii_uppercase() {
        'A' => [0x0E, 0x11, 0x11, 0x1F, 0x11, 0x11, 0x11],
        'B' => [0x1E, 0x11, 0x11, 0x1E, 0x11, 0x11, 0x1E],
        'C' => [0x0E, 0x11, 0x10, 0x10, 0x10, 0x11, 0x0E],
        'D' => [0x1C, 0x12, 0x11, 0x11, 0x11, 0x12, 0x1C],
        'E' => [0x1F, 0x10, 0x10, 0x1E, 0x10, 0x10, 0x1F],
        'F' => [0x1F, 0x10, 0x10, 0x1E, 0x10, 0x10, 0x10],
        'G' => [0x0E, 0x11, 0x10, 0x17, 0x11, 0x11, 0x0F],
        'H' => [0x11, 0x11, 0x11, 0x1F, 0x11, 0x11, 0x11],
        'I' => [0x0E, 0x04, 0x04, 0x04, 0x04, 0x04, 0x0E],
        'J' => [0x07, 0x02, 0x02, 0x02, 0x02, 0x12, 0x0C],
        'K' => [0x11, 0x12, 0x14, 0x18, 0x14, 0x12, 0x11],
        'L' => [0x10, 0x10, 0x10, 0x10, 0x10, 0x10, 0x1F],
        'M' => [0x11, 0x1B, 0x15, 0x15, 0x11, 0x11, 0x11],
        'N' => [0x11, 0x11, 0x19, 0x15, 0x13, 0x11, 0x11],
        'O' => [0x0E, 0x11, 0x11, 0x11, 0x11, 0x11, 0x0E],
        'P' => [0x1E, 0x11, 0x11, 0x1E, 0x10, 0x10, 0x10],
        'Q' => [0x0E, 0x11, 0x11, 0x11, 0x15, 0x12, 0x0D],
        'R' => [0x1E, 0x11, 0x11, 0x1E, 0x14, 0x12, 0x11],
        'S' => [0x0F, 0x10, 0x10, 0x0E, 0x01, 0x01, 0x1E],
        'T' => [0x1F, 0x04, 0x04, 0x04, 0x04, 0x04, 0x04],
        'U' => [0x11, 0x11, 0x11, 0x11, 0x11, 0x11, 0x0E],
        'V' => [0x11, 0x11, 0x11, 0x11, 0x11, 0x0A, 0x04],
        'W' => [0x11, 0x11, 0x11, 0x15, 0x15, 0x15, 0x0A],
        'X' => [0x11, 0x11, 0x0A, 0x04, 0x0A, 0x11, 0x11],
        'Y' => [0x11, 0x11, 0x0A, 0x04, 0x04, 0x04, 0x04],
        'Z' => [0x1F, 0x01, 0x02, 0x04, 0x08, 0x10, 0x1F],
        '0' => [0x0E, 0x11, 0x13, 0x15, 0x19, 0x11, 0x0E],
        '1' => [0x04, 0x0C, 0x04, 0x04, 0x04, 0x04, 0x0E],
        '2' => [0x0E, 0x11, 0x01, 0x02, 0x04, 0x08, 0x1F],
        '3' => [0x1F, 0x02, 0x04, 0x02, 0x01, 0x11, 0x0E],
        '4' => [0x02, 0x06, 0x0A, 0x12, 0x1F, 0x02, 0x02],
        '5' => [0x1F, 0x10, 0x1E, 0x01, 0x01, 0x11, 0x0E],
        '6' => [0x06, 0x08, 0x10, 0x1E, 0x11, 0x11, 0x0E],
        '7' => [0x1F, 0x01, 0x02, 0x04, 0x08, 0x08, 0x08],
        '8' => [0x0E, 0x11, 0x11, 0x0E, 0x11, 0x11, 0x0E],
        '9' => [0x0E, 0x11, 0x11, 0x0F, 0x01, 0x02, 0x0C],
        ' ' => [0; 7],
        '.' => [0, 0, 0, 0, 0, 0x0C, 0x0C],
        ',' => [0, 0, 0, 0, 0x0C, 0x04, 0x08],
        ':' => [0, 0x0C, 0x0C, 0, 0x0C, 0x0C, 0],
        ';' => [0, 0x0C, 0x0C, 0, 0x0C, 0x04, 0x08],
        '-' => [0, 0, 0, 0x1F, 0, 0, 0],
        '_' => [0, 0, 0, 0, 0, 0, 0x1F],
        '/' => [0x01, 0x01, 0x02, 0x04, 0x08, 0x10, 0x10],
        '(' => [0x02, 0x04, 0x08, 0x08, 0x08, 0x04, 0x02],
        ')' => [0x08, 0x04, 0x02, 0x02, 0x02, 0x04, 0x08],
        '[' => [0x0E, 0x08, 0x08, 0x08, 0x08, 0x08, 0x0E],
        ']' => [0x0E, 0x02, 0x02, 0x02, 0x02, 0x02, 0x0E],
        '=' => [0, 0, 0x1F, 0, 0x1F, 0, 0],
        '+' => [0, 0x04, 0x04, 0x1F, 0x04, 0x04, 0],
        '*' => [0, 0x04, 0x15, 0x0E, 0x15, 0x04, 0],
        '%' => [0x18, 0x19, 0x02, 0x04, 0x08, 0x13, 0x03],
        '#' => [0x0A, 0x0A, 0x1F, 0x0A, 0x1F, 0x0A, 0x0A],
        '>' => [0x08, 0x04, 0x02, 0x01, 0x02, 0x04, 0x08],
        '<' => [0x02, 0x04, 0x08, 0x10, 0x08, 0x04, 0x02],
        '\'' => [0x04, 0x04, 0x08, 0, 0, 0, 0],
        _ => [0x0E, 0x11, 0x01, 0x02, 0x04, 0, 0x04],
    }
}

/// Width in pixels of text at a scale (6 px per character at scale 1, less the last gap).
pub fn text_width(s: &str, scale: u32) -> i64 {
    let n = s.chars().count() as i64;
    if n == 0 { 0 } else { (6 * n - 1) * scale as i64 }
}

/// An image with a clip rectangle: nothing is drawn outside it.
pub struct Canvas<'a> {
    img: &'a mut RgbImage,
    clip: [i64; 4], // x0, y0, x1, y1 (exclusive)
}

impl<'a> Canvas<'a> {
    /// A canvas over the whole of `img`.
    pub fn new(img: &'a mut RgbImage) -> Self {
        let (w, h) = img.dimensions();
        Self { img, clip: [0, 0, w as i64, h as i64] }
    }

    /// A canvas clipped to a rectangle (and to this canvas' clip).
    pub fn within(&mut self, r: Rect) -> Canvas<'_> {
        let c = self.clip;
        let clip = [c[0].max(r.x), c[1].max(r.y), c[2].min(r.x + r.w), c[3].min(r.y + r.h)];
        Canvas { img: self.img, clip }
    }

    /// Sets one pixel to `c` (nothing outside the clip).
    pub fn put(&mut self, x: i64, y: i64, c: Color) {
        if x >= self.clip[0] && y >= self.clip[1] && x < self.clip[2] && y < self.clip[3] {
            self.img.put_pixel(x as u32, y as u32, Rgb(c));
        }
    }

    /// Fills the rectangle with `c`, clipped.
    pub fn fill(&mut self, r: Rect, c: Color) {
        for y in r.y.max(self.clip[1])..(r.y + r.h).min(self.clip[3]) {
            for x in r.x.max(self.clip[0])..(r.x + r.w).min(self.clip[2]) {
                self.img.put_pixel(x as u32, y as u32, Rgb(c));
            }
        }
    }

    /// A one-pixel border along the inside of the rectangle.
    pub fn outline(&mut self, r: Rect, c: Color) {
        self.fill(Rect { h: 1, ..r }, c);
        self.fill(Rect { y: r.y + r.h - 1, h: 1, ..r }, c);
        self.fill(Rect { w: 1, ..r }, c);
        self.fill(Rect { x: r.x + r.w - 1, w: 1, ..r }, c);
    }

    /// A filled disc: every pixel whose centre lies within `radius` (at least 0.5 px) of `centre`, pixel
    /// coordinates; nothing when `centre` is not finite.
    pub fn disc(&mut self, centre: Vec2, radius: f32, c: Color) {
        if !centre.is_finite() {
            return;
        }
        let r = radius.max(0.5);
        for y in (centre.y - r).floor() as i64..=(centre.y + r).ceil() as i64 {
            for x in (centre.x - r).floor() as i64..=(centre.x + r).ceil() as i64 {
                if (Vec2::new(x as f32 + 0.5, y as f32 + 0.5) - centre).length_squared() <= r * r {
                    self.put(x, y, c);
                }
            }
        }
    }

    /// A circle of `radius` around `centre` drawn with a pen `width` pixels wide; nothing when not finite
    /// or when the radius exceeds 4096 px.
    pub fn ring(&mut self, centre: Vec2, radius: f32, width: f32, c: Color) {
        if !(centre.is_finite() && radius.is_finite()) || radius > 4096.0 {
            return;
        }
        let steps = ((radius * std::f32::consts::TAU) as usize).clamp(8, 4096);
        for k in 0..steps {
            let t = k as f32 / steps as f32 * std::f32::consts::TAU;
            self.disc(centre + Vec2::new(t.cos(), t.sin()) * radius, width * 0.5, c);
        }
    }

    /// A line `width` pixels wide (1: single pixels), clipped to the canvas first.
    pub fn line(&mut self, a: Vec2, b: Vec2, c: Color, width: f32) {
        let pad = width + 1.0;
        let lo = Vec2::new(self.clip[0] as f32 - pad, self.clip[1] as f32 - pad);
        let hi = Vec2::new(self.clip[2] as f32 + pad, self.clip[3] as f32 + pad);
        let Some((a, b)) = clip_segment(a, b, lo, hi) else { return };
        let steps = (((b - a).length() * 2.0).ceil() as usize).max(1);
        for s in 0..=steps {
            let p = a + (b - a) * (s as f32 / steps as f32);
            if width <= 1.0 {
                self.put(p.x.floor() as i64, p.y.floor() as i64, c);
            } else {
                self.disc(p, width * 0.5, c);
            }
        }
    }

    /// Text with its top-left corner at (x, y); returns its width.
    pub fn text(&mut self, x: i64, y: i64, s: &str, c: Color, scale: u32) -> i64 {
        let k = scale.max(1) as i64;
        for (i, ch) in s.chars().enumerate() {
            let rows = glyph(ch);
            for (row, bits) in rows.iter().enumerate() {
                for col in 0..5 {
                    if bits & (0x10 >> col) != 0 {
                        let (px, py) = (x + (i as i64 * 6 + col) * k, y + row as i64 * k);
                        self.fill(Rect { x: px, y: py, w: k, h: k }, c);
                    }
                }
            }
        }
        text_width(s, scale)
    }
}

/// Liang-Barsky clipping of a segment to a box; `None` when it misses or is not finite.
fn clip_segment(a: Vec2, b: Vec2, lo: Vec2, hi: Vec2) -> Option<(Vec2, Vec2)> {
    if !(a.is_finite() && b.is_finite()) {
        return None;
    }
    let d = b - a;
    let (mut t0, mut t1) = (0.0f32, 1.0f32);
    for (p, q) in [(-d.x, a.x - lo.x), (d.x, hi.x - a.x), (-d.y, a.y - lo.y), (d.y, hi.y - a.y)] {
        if p == 0.0 {
            if q < 0.0 {
                return None;
            }
        } else {
            let t = q / p;
            if p < 0.0 {
                t0 = t0.max(t);
            } else {
                t1 = t1.min(t);
            }
            if t0 > t1 {
                return None;
            }
        }
    }
    Some((a + d * t0, a + d * t1))
}

/// An axis-aligned pixel rectangle: top-left corner (x, y), width and height; it covers x..x + w, y..y + h.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Rect {
    /// Left edge (first column), pixels.
    pub x: i64,
    /// Top edge (first row), pixels.
    pub y: i64,
    /// Width in pixels.
    pub w: i64,
    /// Height in pixels.
    pub h: i64,
}

impl Rect {
    /// The rectangle's centre, pixel coordinates.
    pub fn centre(&self) -> Vec2 {
        Vec2::new(self.x as f32 + self.w as f32 * 0.5, self.y as f32 + self.h as f32 * 0.5)
    }
}

impl Canvas<'_> {
    /// Mixes `c` into the pixel at (x, y) with weight `alpha` (0: unchanged, 1: `c`).
    pub fn blend(&mut self, x: i64, y: i64, c: Color, alpha: f32) {
        if x >= self.clip[0] && y >= self.clip[1] && x < self.clip[2] && y < self.clip[3] {
            let p = self.img.get_pixel_mut(x as u32, y as u32);
            for k in 0..3 {
                p.0[k] = (p.0[k] as f32 * (1.0 - alpha) + c[k] as f32 * alpha) as u8;
            }
        }
    }

    /// The image's width and height.
    pub fn size(&self) -> (i64, i64) {
        (self.img.width() as i64, self.img.height() as i64)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const PANEL: Color = [255, 255, 255];
    const INK: Color = [30, 30, 30];

    #[test]
    fn the_font_draws_known_glyphs_and_a_question_mark_for_the_rest() {
        assert_eq!(text_width("WALK", 1), 23);
        assert_eq!(text_width("WALK", 2), 46);
        assert_eq!(glyph('a'), glyph('A'));
        assert_eq!(glyph('~'), glyph('?'));
        let mut img = RgbImage::from_pixel(40, 10, Rgb(PANEL));
        Canvas::new(&mut img).text(1, 1, "I", INK, 1);
        // 'I': a bar of three on top and bottom, one column between.
        let ink: Vec<(u32, u32)> =
            img.enumerate_pixels().filter(|(_, _, p)| p.0 == INK).map(|(x, y, _)| (x, y)).collect();
        assert_eq!(ink.len(), 3 + 5 + 3);
        assert!(ink.contains(&(2, 1)) && ink.contains(&(4, 7)) && ink.contains(&(3, 4)));
    }

    #[test]
    fn drawing_stays_inside_the_clip() {
        let mut img = RgbImage::from_pixel(40, 20, Rgb([255, 255, 255]));
        let mut canvas = Canvas::new(&mut img);
        let mut inner = canvas.within(Rect { x: 5, y: 5, w: 10, h: 10 });
        inner.line(Vec2::new(-100.0, 10.0), Vec2::new(100.0, 10.0), [0, 0, 0], 3.0);
        inner.disc(Vec2::new(10.0, 10.0), 20.0, [0, 0, 0]);
        inner.text(0, 0, "TEXT", [0, 0, 0], 2);
        for (x, y, p) in img.enumerate_pixels() {
            if p.0 == [0, 0, 0] {
                assert!((5..15).contains(&x) && (5..15).contains(&y), "({x}, {y})");
            }
        }
        let mut canvas = Canvas::new(&mut img);
        canvas.blend(0, 0, [0, 0, 0], 0.5);
        assert_eq!(img.get_pixel(0, 0).0, [127, 127, 127]);
    }
}

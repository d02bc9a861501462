//! A top view of a map and a route as a PNG: people look at a path, they don't read it.
//!
//! Seen from above (+Y), X to the right and Z downwards. Free cells show the smoothed heat (white
//! -> yellow -> red, on a log scale), raw obstacles are dark slate, light lines mark every metre
//! (darker every 5 m), the route is a blue line with a dot per waypoint, and key points are rings:
//! green for the start, red for the final goal, orange between.

use std::path::Path;

use bevy::math::Vec2;
use image::{Rgb, RgbImage};

use super::ObstacleMap;

/// What to draw besides the map.
#[derive(Clone, Debug, Default)]
pub struct Overlay {
    /// Route polylines on the floor (x, z), each drawn as a line with waypoint dots.
    pub paths: Vec<Vec<Vec2>>,
    /// Key points in route order.
    pub key_points: Vec<Vec2>,
    /// Extra marks (for example snapped-from positions), drawn as small grey crosses.
    pub marks: Vec<Vec2>,
}

/// Pixels per cell by default.
pub const DEFAULT_SCALE: u32 = 6;

const PATH_COLORS: [[u8; 3]; 4] = [[30, 90, 220], [150, 40, 180], [0, 150, 150], [90, 90, 90]];

fn heat(v: f32, max: f32) -> [u8; 3] {
    if v <= 0.0 || max <= 0.0 {
        return [255, 255, 255];
    }
    let t = ((1.0 + v).ln() / (1.0 + max).ln()).clamp(0.0, 1.0);
    // White -> yellow -> orange -> red.
    let lerp = |a: [f32; 3], b: [f32; 3], s: f32| [0, 1, 2].map(|i| (a[i] + (b[i] - a[i]) * s) as u8);
    if t < 0.5 {
        lerp([255.0, 255.0, 255.0], [255.0, 220.0, 80.0], t * 2.0)
    } else {
        lerp([255.0, 220.0, 80.0], [215.0, 40.0, 30.0], (t - 0.5) * 2.0)
    }
}

/// Renders the map and the overlay.
pub fn render(map: &ObstacleMap, overlay: &Overlay, scale: u32) -> RgbImage {
    let scale = scale.clamp(1, 64);
    let (w, h) = map.size();
    let (iw, ih) = (w as u32 * scale, h as u32 * scale);
    let mut img = RgbImage::new(iw.max(1), ih.max(1));
    // Heat scale: the 99th percentile of the free cells' smoothed values.
    let mut values: Vec<f32> = (0..w * h)
        .filter(|&i| map.raw_values()[i] < map.config().min_points)
        .map(|i| map.smoothed_values()[i])
        .filter(|v| *v > 0.0)
        .collect();
    values.sort_by(f32::total_cmp);
    let max = values.get(values.len().saturating_sub(1) * 99 / 100).copied().unwrap_or(1.0);
    for z in 0..h {
        for x in 0..w {
            let i = x + z * w;
            let color = if map.raw_values()[i] >= map.config().min_points {
                [52, 60, 72]
            } else {
                heat(map.smoothed_values()[i], max)
            };
            for py in 0..scale {
                for px in 0..scale {
                    img.put_pixel(x as u32 * scale + px, z as u32 * scale + py, Rgb(color));
                }
            }
        }
    }
    // Metre grid.
    let cs = map.cell_size();
    let to_px = |p: Vec2| (p - map.origin()) / cs * scale as f32;
    let [min, max_e] = map.extent();
    let blend = |img: &mut RgbImage, x: u32, y: u32, c: [u8; 3], a: f32| {
        if x < img.width() && y < img.height() {
            let p = img.get_pixel_mut(x, y);
            for k in 0..3 {
                p.0[k] = (p.0[k] as f32 * (1.0 - a) + c[k] as f32 * a) as u8;
            }
        }
    };
    let first = min.x.ceil() as i32;
    for m in first..=max_e.x.floor() as i32 {
        let px = to_px(Vec2::new(m as f32, 0.0)).x.round() as u32;
        let a = if m % 5 == 0 { 0.45 } else { 0.2 };
        for y in 0..ih {
            blend(&mut img, px, y, [60, 60, 60], a);
        }
    }
    for m in min.y.ceil() as i32..=max_e.y.floor() as i32 {
        let py = to_px(Vec2::new(0.0, m as f32)).y.round() as u32;
        let a = if m % 5 == 0 { 0.45 } else { 0.2 };
        for x in 0..iw {
            blend(&mut img, x, py, [60, 60, 60], a);
        }
    }
    let dot = |img: &mut RgbImage, c: Vec2, r: f32, color: [u8; 3]| {
        let (x0, x1) = ((c.x - r).floor() as i64, (c.x + r).ceil() as i64);
        let (y0, y1) = ((c.y - r).floor() as i64, (c.y + r).ceil() as i64);
        for y in y0..=y1 {
            for x in x0..=x1 {
                let d = Vec2::new(x as f32 + 0.5, y as f32 + 0.5) - c;
                if d.length() <= r && x >= 0 && y >= 0 {
                    blend(img, x as u32, y as u32, color, 1.0);
                }
            }
        }
    };
    let ring = |img: &mut RgbImage, c: Vec2, r: f32, t: f32, color: [u8; 3]| {
        let (x0, x1) = ((c.x - r - t).floor() as i64, (c.x + r + t).ceil() as i64);
        let (y0, y1) = ((c.y - r - t).floor() as i64, (c.y + r + t).ceil() as i64);
        for y in y0..=y1 {
            for x in x0..=x1 {
                let d = (Vec2::new(x as f32 + 0.5, y as f32 + 0.5) - c).length();
                if (d - r).abs() <= t && x >= 0 && y >= 0 {
                    blend(img, x as u32, y as u32, color, 1.0);
                }
            }
        }
    };
    let width = (scale as f32 * 0.35).max(1.0);
    for (k, path) in overlay.paths.iter().enumerate() {
        let color = PATH_COLORS[k % PATH_COLORS.len()];
        for seg in path.windows(2) {
            let (a, b) = (to_px(seg[0]), to_px(seg[1]));
            let steps = ((b - a).length().ceil() as usize).max(1);
            for s in 0..=steps {
                dot(&mut img, a + (b - a) * (s as f32 / steps as f32), width, color);
            }
        }
        for p in path {
            dot(&mut img, to_px(*p), width * 2.2, color);
            dot(&mut img, to_px(*p), width * 1.0, [255, 255, 255]);
        }
    }
    for m in &overlay.marks {
        let c = to_px(*m);
        let r = scale as f32;
        for s in -(r as i64)..=(r as i64) {
            for (x, y) in [(c.x + s as f32, c.y + s as f32), (c.x + s as f32, c.y - s as f32)] {
                if x >= 0.0 && y >= 0.0 {
                    blend(&mut img, x as u32, y as u32, [90, 90, 90], 1.0);
                }
            }
        }
    }
    let n = overlay.key_points.len();
    for (k, p) in overlay.key_points.iter().enumerate() {
        let color = if k == 0 {
            [20, 160, 60]
        } else if k + 1 == n {
            [210, 30, 30]
        } else {
            [240, 140, 0]
        };
        let c = to_px(*p);
        ring(&mut img, c, scale as f32 * 2.2, scale as f32 * 0.45, color);
        dot(&mut img, c, scale as f32 * 0.9, color);
    }
    img
}

/// Renders and writes a PNG.
pub fn write_png(map: &ObstacleMap, overlay: &Overlay, scale: u32, path: &Path) -> Result<(), image::ImageError> {
    render(map, overlay, scale).save_with_format(path, image::ImageFormat::Png)
}

#[cfg(test)]
mod tests {
    use bevy::math::Vec3;

    use super::*;
    use crate::nav::{FloorHeight, MapConfig};

    #[test]
    fn obstacles_paths_and_key_points_show() {
        let mut p: Vec<Vec3> =
            (0..40).flat_map(|i| (0..40).map(move |j| Vec3::new(i as f32 * 0.1, 0.0, j as f32 * 0.1))).collect();
        p.extend((0..10).map(|i| Vec3::new(2.05, 0.5 + i as f32 * 0.1, 2.05)));
        let map = ObstacleMap::from_points(&p, None, MapConfig { floor: FloorHeight::At(0.0), ..Default::default() })
            .unwrap();
        let overlay = Overlay {
            paths: vec![vec![Vec2::new(0.55, 0.55), Vec2::new(3.55, 0.55)]],
            key_points: vec![Vec2::new(0.55, 0.55), Vec2::new(3.55, 0.55)],
            marks: vec![],
        };
        let img = render(&map, &overlay, 6);
        assert_eq!(img.dimensions(), (40 * 6, 40 * 6));
        assert_eq!(img.get_pixel(20 * 6 + 3, 20 * 6 + 3).0, [52, 60, 72]);
        // Start ring is green-ish, goal red-ish, the path blue in between.
        assert_eq!(img.get_pixel(5 * 6 + 3, 5 * 6 + 3).0, [20, 160, 60]);
        assert_eq!(img.get_pixel(35 * 6 + 3, 5 * 6 + 3).0, [210, 30, 30]);
        assert_eq!(img.get_pixel(20 * 6, 5 * 6 + 3).0, PATH_COLORS[0]);
        // Heat near the obstacle is not white.
        assert_ne!(img.get_pixel(21 * 6 + 3, 20 * 6 + 3).0, [255, 255, 255]);
    }
}

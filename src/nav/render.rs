//! A top view of a map and a route as a PNG: people look at a path, they don't read it.
//!
//! Seen from above (+Y), X to the right and Z downwards. Free cells show the smoothed heat (white
//! -> yellow -> red, on a log scale), raw obstacles are dark slate, light lines mark every metre
//! (darker every 5 m), the route is a blue line with a dot per waypoint, and key points are rings:
//! green for the start, red for the final goal, orange between.

use std::path::Path;

use bevy::math::Vec2;
use image::RgbImage;

use super::ObstacleMap;
use crate::raster::{Canvas, Rect};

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
    let mut canvas = Canvas::new(&mut img);
    // Heat scale: the 99th percentile of the free cells' smoothed values.
    let mut values: Vec<f32> = (0..w * h)
        .filter(|&i| map.raw_values()[i] < map.config().min_points)
        .map(|i| map.smoothed_values()[i])
        .filter(|v| *v > 0.0)
        .collect();
    values.sort_by(f32::total_cmp);
    let max = values.get(values.len().saturating_sub(1) * 99 / 100).copied().unwrap_or(1.0);
    let k = scale as i64;
    for z in 0..h {
        for x in 0..w {
            let i = x + z * w;
            let color = if map.raw_values()[i] >= map.config().min_points {
                [52, 60, 72]
            } else {
                heat(map.smoothed_values()[i], max)
            };
            canvas.fill(Rect { x: x as i64 * k, y: z as i64 * k, w: k, h: k }, color);
        }
    }
    // Metre grid.
    let cs = map.cell_size();
    let to_px = |p: Vec2| (p - map.origin()) / cs * scale as f32;
    let [min, max_e] = map.extent();
    for m in min.x.ceil() as i32..=max_e.x.floor() as i32 {
        let px = to_px(Vec2::new(m as f32, 0.0)).x.round() as i64;
        let a = if m % 5 == 0 { 0.45 } else { 0.2 };
        for y in 0..ih as i64 {
            canvas.blend(px, y, [60, 60, 60], a);
        }
    }
    for m in min.y.ceil() as i32..=max_e.y.floor() as i32 {
        let py = to_px(Vec2::new(0.0, m as f32)).y.round() as i64;
        let a = if m % 5 == 0 { 0.45 } else { 0.2 };
        for x in 0..iw as i64 {
            canvas.blend(x, py, [60, 60, 60], a);
        }
    }
    let width = (scale as f32 * 0.35).max(1.0);
    for (k, path) in overlay.paths.iter().enumerate() {
        let color = PATH_COLORS[k % PATH_COLORS.len()];
        for seg in path.windows(2) {
            canvas.line(to_px(seg[0]), to_px(seg[1]), color, 2.0 * width);
        }
        for p in path {
            canvas.disc(to_px(*p), width * 2.2, color);
            canvas.disc(to_px(*p), width * 1.0, [255, 255, 255]);
        }
    }
    for m in &overlay.marks {
        let (c, r) = (to_px(*m), scale as f32);
        canvas.line(c - Vec2::splat(r), c + Vec2::splat(r), [90, 90, 90], 1.0);
        canvas.line(c + Vec2::new(-r, r), c + Vec2::new(r, -r), [90, 90, 90], 1.0);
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
        canvas.ring(c, scale as f32 * 2.2, scale as f32 * 0.9, color);
        canvas.disc(c, scale as f32 * 0.9, color);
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

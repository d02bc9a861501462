//! Loss rows in a CSV file, kept across resumed runs, and their plot.

use std::fs::OpenOptions;
use std::io::Write;
use std::path::{Path, PathBuf};

use image::{Rgb, RgbImage};

use super::LearnError;
use crate::raster::{Canvas, Color, Rect, text_width};
use bevy::math::Vec2;

/// A CSV of loss values: a header `step,name1,name2,...` then one row per logged step.
///
/// Every [`append`](Self::append) writes its row to disk at once, so a killed run keeps its log;
/// [`resume`](Self::resume) reloads it and drops the rows after the checkpoint's step (they
/// will be logged again).
#[derive(Debug, Clone)]
pub struct LossLog {
    path: PathBuf,
    columns: Vec<String>,
    rows: Vec<(u64, Vec<f64>)>,
}

impl LossLog {
    /// A new, empty log at `path` (an existing file is replaced).
    pub fn create(path: &Path, columns: &[&str]) -> Result<Self, LearnError> {
        let log =
            Self { path: path.to_path_buf(), columns: columns.iter().map(|c| c.to_string()).collect(), rows: vec![] };
        log.rewrite()?;
        Ok(log)
    }

    /// Reloads the log at `path`, keeping the rows up to `up_to_step`; a missing file starts empty.
    /// The header must name the same columns.
    pub fn resume(path: &Path, columns: &[&str], up_to_step: u64) -> Result<Self, LearnError> {
        if !path.exists() {
            return Self::create(path, columns);
        }
        let mut log = Self::load(path)?;
        if log.columns.iter().map(String::as_str).ne(columns.iter().copied()) {
            return Err(LearnError::Csv {
                path: path.to_path_buf(),
                line: 1,
                reason: format!("columns {:?}, this run logs {:?}", log.columns, columns),
            });
        }
        log.rows.retain(|(step, _)| *step <= up_to_step);
        log.rewrite()?;
        Ok(log)
    }

    /// Reads a log without changing it.
    pub fn load(path: &Path) -> Result<Self, LearnError> {
        let text = std::fs::read_to_string(path).map_err(LearnError::io(path))?;
        let mut lines = text.lines();
        let bad = |line: usize, reason: String| LearnError::Csv { path: path.to_path_buf(), line, reason };
        let header = lines.next().ok_or_else(|| bad(1, "empty file, expected a header".into()))?;
        let mut names = header.split(',');
        if names.next() != Some("step") {
            return Err(bad(1, format!("header {header:?} does not start with `step`")));
        }
        let columns: Vec<String> = names.map(str::to_string).collect();
        let mut rows = Vec::new();
        for (i, line) in lines.enumerate() {
            let number = i + 2;
            if line.trim().is_empty() {
                continue;
            }
            let mut fields = line.split(',');
            let step = fields
                .next()
                .and_then(|s| s.trim().parse::<u64>().ok())
                .ok_or_else(|| bad(number, format!("bad step in {line:?}")))?;
            let values: Vec<f64> = fields
                .map(|f| f.trim().parse::<f64>().map_err(|_| bad(number, format!("bad number {f:?}"))))
                .collect::<Result<_, _>>()?;
            if values.len() != columns.len() {
                return Err(bad(number, format!("{} values, the header names {}", values.len(), columns.len())));
            }
            rows.push((step, values));
        }
        Ok(Self { path: path.to_path_buf(), columns, rows })
    }

    /// The CSV file the log writes to.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// The value column names, in order (the header without its leading `step`).
    pub fn columns(&self) -> &[String] {
        &self.columns
    }

    /// `(step, values in column order)`.
    pub fn rows(&self) -> &[(u64, Vec<f64>)] {
        &self.rows
    }

    /// Appends one row (values in column order) to memory and to the file.
    pub fn append(&mut self, step: u64, values: &[f64]) -> Result<(), LearnError> {
        if values.len() != self.columns.len() {
            return Err(LearnError::Csv {
                path: self.path.clone(),
                line: self.rows.len() + 2,
                reason: format!("{} values for {} columns", values.len(), self.columns.len()),
            });
        }
        let mut file =
            OpenOptions::new().append(true).create(true).open(&self.path).map_err(LearnError::io(&self.path))?;
        file.write_all(row_text(step, values).as_bytes()).map_err(LearnError::io(&self.path))?;
        self.rows.push((step, values.to_vec()));
        Ok(())
    }

    /// Appends one row given by name; columns that are not named are written as NaN.
    pub fn append_named(&mut self, step: u64, values: &[(&str, f64)]) -> Result<(), LearnError> {
        let row: Vec<f64> =
            self.columns.iter().map(|c| values.iter().find(|(n, _)| n == c).map_or(f64::NAN, |(_, v)| *v)).collect();
        self.append(step, &row)
    }

    fn rewrite(&self) -> Result<(), LearnError> {
        if let Some(dir) = self.path.parent().filter(|d| !d.as_os_str().is_empty()) {
            std::fs::create_dir_all(dir).map_err(LearnError::io(dir))?;
        }
        let mut text = String::from("step");
        for c in &self.columns {
            text.push(',');
            text.push_str(c);
        }
        text.push('\n');
        for (step, values) in &self.rows {
            text.push_str(&row_text(*step, values));
        }
        std::fs::write(&self.path, text).map_err(LearnError::io(&self.path))
    }

    /// The loss curves as an image: log-scale y axis with decade ticks, one polyline per column,
    /// a legend. Non-positive and non-finite values are left out (they have no logarithm).
    pub fn plot(&self, width: u32, height: u32) -> RgbImage {
        let width = width.max(160);
        let height = height.max(120);
        let mut image = RgbImage::from_pixel(width, height, Rgb([255, 255, 255]));
        let mut canvas = Canvas::new(&mut image);
        let (left, right, top, bottom) = (58i64, width as i64 - 12, 12i64, height as i64 - 26);
        let axis: Color = [40, 40, 40];
        let grid: Color = [225, 225, 225];
        let hline = |c: &mut Canvas, x0: i64, x1: i64, y: i64, color: Color| {
            c.fill(Rect { x: x0, y, w: x1 - x0 + 1, h: 1 }, color)
        };
        let vline = |c: &mut Canvas, x: i64, y0: i64, y1: i64, color: Color| {
            c.fill(Rect { x, y: y0, w: 1, h: y1 - y0 + 1 }, color)
        };

        let positive = self.rows.iter().flat_map(|(_, v)| v.iter().copied()).filter(|v| v.is_finite() && *v > 0.0);
        let (lo, hi) = positive.fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), v| (lo.min(v), hi.max(v)));
        let (log_lo, log_hi) = if lo.is_finite() {
            let (a, b) = (lo.log10().floor(), hi.log10().ceil());
            (a, if b > a { b } else { a + 1.0 })
        } else {
            (-3.0, 0.0)
        };
        let first_step = self.rows.first().map_or(0, |r| r.0) as f64;
        let last_step = self.rows.last().map_or(1, |r| r.0) as f64;
        let step_span = (last_step - first_step).max(1.0);
        let to_x = |step: f64| left + ((step - first_step) / step_span * (right - left) as f64).round() as i64;
        let to_y = |v: f64| bottom - ((v.log10() - log_lo) / (log_hi - log_lo) * (bottom - top) as f64).round() as i64;

        // Decade grid lines and labels (every other one when there are many).
        let decades = (log_hi - log_lo) as i64;
        let every = ((decades + 5) / 6).max(1);
        for d in 0..=decades {
            let exponent = log_lo as i64 + d;
            let y = to_y(10f64.powi(exponent as i32));
            hline(&mut canvas, left, right, y, grid);
            if d % every == 0 {
                let label = format!("1E{exponent}");
                canvas.text(left - 6 - text_width(&label, 2), y - 7, &label, axis, 2);
            }
        }
        for i in 0..=4 {
            let step = first_step + step_span * i as f64 / 4.0;
            let x = to_x(step);
            vline(&mut canvas, x, top, bottom, grid);
            let label = format!("{}", step.round() as u64);
            let w = text_width(&label, 2);
            canvas.text((x - w / 2).clamp(0, width as i64 - w), bottom + 8, &label, axis, 2);
        }
        hline(&mut canvas, left, right, bottom, axis);
        vline(&mut canvas, left, top, bottom, axis);

        for (c, name) in self.columns.iter().enumerate() {
            let color = PALETTE[c % PALETTE.len()];
            let mut previous: Option<Vec2> = None;
            for (step, values) in &self.rows {
                let v = values[c];
                if !(v.is_finite() && v > 0.0) {
                    previous = None;
                    continue;
                }
                let (x, y) = (to_x(*step as f64), to_y(v));
                // A small marker too, so that sparse columns (a validation loss) show up.
                canvas.fill(Rect { x: x - 1, y: y - 1, w: 3, h: 3 }, color);
                let point = Vec2::new(x as f32 + 0.5, y as f32 + 0.5);
                if let Some(p) = previous {
                    canvas.line(p, point, color, 2.0);
                }
                previous = Some(point);
            }
            let legend_y = top + 4 + c as i64 * 18;
            let legend_x = right - 6 - text_width(name, 2);
            canvas.fill(Rect { x: legend_x - 22, y: legend_y + 5, w: 17, h: 3 }, color);
            canvas.text(legend_x, legend_y, name, color, 2);
        }
        image
    }

    /// Writes [`plot`](Self::plot) (800 x 480) as a PNG.
    pub fn plot_png(&self, path: &Path) -> Result<(), LearnError> {
        self.plot(800, 480)
            .save_with_format(path, image::ImageFormat::Png)
            .map_err(|e| LearnError::Image { path: path.to_path_buf(), reason: e.to_string() })
    }
}

const PALETTE: [Color; 8] = [
    [31, 119, 180],
    [214, 39, 40],
    [44, 160, 44],
    [255, 127, 14],
    [148, 103, 189],
    [140, 86, 75],
    [227, 119, 194],
    [23, 190, 207],
];

fn row_text(step: u64, values: &[f64]) -> String {
    let mut text = step.to_string();
    for v in values {
        text.push(',');
        text.push_str(&format!("{v}"));
    }
    text.push('\n');
    text
}

#[cfg(test)]
mod tests {
    use super::*;

    fn temp_dir(name: &str) -> PathBuf {
        let dir = std::env::temp_dir().join(format!("hosig_learn_{name}_{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        dir
    }

    #[test]
    fn rows_survive_a_reload_and_resume_drops_later_steps() {
        let dir = temp_dir("loss_log");
        let path = dir.join("loss.csv");
        let mut log = LossLog::create(&path, &["loss", "kl"]).unwrap();
        for step in [10, 20, 30] {
            log.append(step, &[1.0 / step as f64, 0.5]).unwrap();
        }
        log.append_named(40, &[("kl", 0.25)]).unwrap();
        let text = std::fs::read_to_string(&path).unwrap();
        assert!(text.starts_with("step,loss,kl\n10,0.1,0.5\n"), "{text}");

        let reloaded = LossLog::load(&path).unwrap();
        assert_eq!(reloaded.rows().len(), 4);
        assert!(reloaded.rows()[3].1[0].is_nan());
        assert_eq!(reloaded.rows()[3].1[1], 0.25);

        let mut resumed = LossLog::resume(&path, &["loss", "kl"], 20).unwrap();
        assert_eq!(resumed.rows().iter().map(|r| r.0).collect::<Vec<_>>(), vec![10, 20]);
        resumed.append(30, &[0.03, 0.4]).unwrap();
        assert_eq!(LossLog::load(&path).unwrap().rows().len(), 3);

        let err = LossLog::resume(&path, &["loss"], 20).unwrap_err();
        assert!(matches!(err, LearnError::Csv { line: 1, .. }), "{err}");
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn malformed_rows_name_their_line() {
        let dir = temp_dir("loss_log_bad");
        let path = dir.join("loss.csv");
        std::fs::write(&path, "step,loss\n1,0.5\n2,abc\n").unwrap();
        let err = LossLog::load(&path).unwrap_err();
        assert!(matches!(err, LearnError::Csv { line: 3, .. }), "{err}");
        assert!(err.to_string().contains("loss.csv"));
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn plot_draws_each_curve_in_its_colour() {
        let dir = temp_dir("loss_plot");
        let path = dir.join("loss.csv");
        let mut log = LossLog::create(&path, &["loss", "kl"]).unwrap();
        for step in 0..50u64 {
            log.append(step * 10, &[1.0 / (1.0 + step as f64), 1e-3 * (1.0 + step as f64)]).unwrap();
        }
        let image = log.plot(400, 300);
        let count = |c: Rgb<u8>| image.pixels().filter(|p| **p == c).count();
        assert!(count(Rgb(PALETTE[0])) > 200, "loss curve");
        assert!(count(Rgb(PALETTE[1])) > 200, "kl curve");
        let png = dir.join("loss.png");
        log.plot_png(&png).unwrap();
        assert!(std::fs::metadata(&png).unwrap().len() > 1000);
        std::fs::remove_dir_all(&dir).unwrap();
    }
}

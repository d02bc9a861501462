//! A one-line progress bar on stderr.

use std::io::Write;
use std::time::{Duration, Instant};

/// A progress bar redrawn in place (`\r`) at most every `interval`:
/// `train sgap [#####.....] 1200/6000 loss=0.0312 pose=0.011 | 41.2 steps/s | ETA 1m56s`.
#[derive(Debug)]
pub struct Progress {
    label: String,
    total: u64,
    /// The step this run started from (a resumed run counts its speed from there).
    start_step: u64,
    started: Instant,
    last_draw: Option<Instant>,
    interval: Duration,
    enabled: bool,
    drew: bool,
}

impl Progress {
    /// A bar for steps `start_step..total`.
    pub fn new(label: impl Into<String>, start_step: u64, total: u64) -> Self {
        Self {
            label: label.into(),
            total,
            start_step,
            started: Instant::now(),
            last_draw: None,
            interval: Duration::from_millis(200),
            enabled: true,
            drew: false,
        }
    }

    /// A bar that computes but never prints (tests, `--quiet`).
    pub fn hidden(mut self) -> Self {
        self.enabled = false;
        self
    }

    /// Steps per second since the start of this run.
    pub fn steps_per_second(&self, step: u64) -> f64 {
        let elapsed = self.started.elapsed().as_secs_f64();
        if elapsed <= 0.0 { 0.0 } else { step.saturating_sub(self.start_step) as f64 / elapsed }
    }

    /// The line drawn for `step` with these named values (no carriage return).
    pub fn line(&self, step: u64, values: &[(&str, f64)]) -> String {
        const WIDTH: u64 = 24;
        let done = (step.min(self.total) * WIDTH).checked_div(self.total).unwrap_or(WIDTH);
        let bar: String = (0..WIDTH).map(|i| if i < done { '#' } else { '.' }).collect();
        let mut line = format!("{} [{bar}] {step}/{}", self.label, self.total);
        for (name, value) in values {
            line.push_str(&format!(" {name}={}", format_value(*value)));
        }
        let rate = self.steps_per_second(step);
        line.push_str(&format!(" | {rate:.1} steps/s"));
        if rate > 0.0 && step < self.total {
            let eta = (self.total - step) as f64 / rate;
            line.push_str(&format!(" | ETA {}", format_duration(eta)));
        }
        line
    }

    /// Redraws the bar if `interval` has passed since the last draw (or at the last step).
    pub fn tick(&mut self, step: u64, values: &[(&str, f64)]) {
        let now = Instant::now();
        let due = self.last_draw.is_none_or(|t| now.duration_since(t) >= self.interval) || step >= self.total;
        if !due || !self.enabled {
            return;
        }
        self.last_draw = Some(now);
        self.drew = true;
        let line = self.line(step, values);
        let mut err = std::io::stderr().lock();
        // Padding clears the tail of a longer previous line.
        let _ = write!(err, "\r{line:<110}");
        let _ = err.flush();
    }

    /// Prints a message on its own line without breaking the bar.
    pub fn println(&mut self, message: &str) {
        if !self.enabled {
            return;
        }
        let mut err = std::io::stderr().lock();
        if self.drew {
            let _ = write!(err, "\r{:<110}\r", "");
        }
        let _ = writeln!(err, "{message}");
        self.last_draw = None;
    }

    /// Ends the bar's line.
    pub fn finish(&mut self) {
        if self.enabled && self.drew {
            eprintln!();
        }
        self.drew = false;
    }
}

fn format_value(v: f64) -> String {
    let a = v.abs();
    if !v.is_finite() {
        format!("{v}")
    } else if a != 0.0 && !(1e-3..1e4).contains(&a) {
        format!("{v:.3e}")
    } else {
        format!("{v:.4}")
    }
}

fn format_duration(seconds: f64) -> String {
    let s = seconds.round() as u64;
    if s >= 3600 {
        format!("{}h{:02}m", s / 3600, (s % 3600) / 60)
    } else if s >= 60 {
        format!("{}m{:02}s", s / 60, s % 60)
    } else {
        format!("{s}s")
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn line_shows_step_values_and_a_proportional_bar() {
        let progress = Progress::new("train", 0, 100).hidden();
        let line = progress.line(50, &[("loss", 0.25), ("kl", 2.0e-5)]);
        assert!(line.starts_with("train [############............] 50/100"), "{line}");
        assert!(line.contains("loss=0.2500"), "{line}");
        assert!(line.contains("kl=2.000e-5"), "{line}");
        assert!(line.contains("steps/s"), "{line}");
    }

    #[test]
    fn durations_read_naturally() {
        assert_eq!(format_duration(42.4), "42s");
        assert_eq!(format_duration(125.0), "2m05s");
        assert_eq!(format_duration(3.0 * 3600.0 + 61.0), "3h01m");
    }

    #[test]
    fn speed_counts_from_the_resumed_step() {
        let progress = Progress::new("x", 1000, 2000).hidden();
        std::thread::sleep(Duration::from_millis(20));
        let rate = progress.steps_per_second(1010);
        assert!(rate > 0.0 && rate < 10.0 / 0.02 + 1.0, "{rate}");
    }
}

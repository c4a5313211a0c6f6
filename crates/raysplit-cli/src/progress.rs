//! A dependency-free progress bar on stderr, shown only on a terminal and only for work
//! that lasts longer than a moment.

use std::io::{IsTerminal, Write};
use std::sync::Mutex;
use std::time::{Duration, Instant};

/// Progress bar state; safe to update from worker threads.
pub struct Bar {
    enabled: bool,
    label: String,
    start: Instant,
    last: Mutex<Option<Instant>>,
}

impl Bar {
    /// A bar that draws only when `enabled` and stderr is a terminal.
    pub fn new(enabled: bool, label: &str) -> Self {
        Bar {
            enabled: enabled && std::io::stderr().is_terminal(),
            label: label.to_string(),
            start: Instant::now(),
            last: Mutex::new(None),
        }
    }

    /// Redraws at most 10 times a second, and not during the first half second.
    pub fn update(&self, done: usize, total: usize) {
        if !self.enabled || total == 0 {
            return;
        }
        let now = Instant::now();
        let elapsed = now - self.start;
        if elapsed < Duration::from_millis(500) {
            return;
        }
        let Ok(mut last) = self.last.lock() else {
            return;
        };
        if last.is_some_and(|l| now - l < Duration::from_millis(100)) {
            return;
        }
        *last = Some(now);
        let frac = done as f64 / total as f64;
        let width = 30;
        #[allow(clippy::cast_possible_truncation, clippy::cast_sign_loss)]
        let filled = ((frac * width as f64) as usize).min(width);
        let eta = if frac > 0.0 { elapsed.as_secs_f64() * (1.0 - frac) / frac } else { 0.0 };
        eprint!(
            "\r{} [{}{}] {:5.1}%  eta {:.0} s ",
            self.label,
            "#".repeat(filled),
            " ".repeat(width - filled),
            100.0 * frac,
            eta
        );
        let _ = std::io::stderr().flush();
    }

    /// Clears the bar's line.
    pub fn finish(&self) {
        if self.enabled && self.last.lock().is_ok_and(|l| l.is_some()) {
            eprint!("\r{}\r", " ".repeat(self.label.len() + 60));
        }
    }
}

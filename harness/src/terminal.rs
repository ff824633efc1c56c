//! The terminal during long commands: one progress area (bars of `run`, `compare`, `table6`
//! and `campaign`) that log lines pass through, so that the cores' warnings (safe stops, lost
//! heartbeats) are printed whole between the bar's redraws instead of breaking it into
//! fragments. Off when stderr is not a terminal: CI logs and pipes get the plain lines.

use std::io::{self, IsTerminal as _, Write};
use std::sync::OnceLock;

use indicatif::{MultiProgress, ProgressBar, ProgressDrawTarget, ProgressStyle};

/// The process's progress area, on stderr when that is a terminal, hidden otherwise.
fn progress_area() -> &'static MultiProgress {
    static AREA: OnceLock<MultiProgress> = OnceLock::new();
    AREA.get_or_init(|| {
        let target =
            if io::stderr().is_terminal() { ProgressDrawTarget::stderr() } else { ProgressDrawTarget::hidden() };
        MultiProgress::with_draw_target(target)
    })
}

/// A bar of `total` steps in the progress area; hidden for fewer than two steps (one run has
/// nothing to count) and when stderr is not a terminal.
pub fn progress_bar(total: usize) -> ProgressBar {
    if total < 2 || progress_area().is_hidden() {
        return ProgressBar::hidden();
    }
    let bar = ProgressBar::new(total as u64);
    if let Ok(style) = ProgressStyle::with_template("{bar:30} {pos}/{len} {elapsed} {msg}") {
        bar.set_style(style);
    }
    progress_area().add(bar)
}

/// Run `print` with the bars taken off the screen, then redraw them: for the tables a command
/// prints between runs.
pub fn suspended<R>(print: impl FnOnce() -> R) -> R {
    progress_area().suspend(print)
}

/// Where the log's stderr layer writes (`tracing_subscriber::fmt::layer().with_writer(..)`):
/// each formatted event is written in one piece with the bars off the screen.
pub fn log_writer() -> LogWriter<io::Stderr> {
    LogWriter { area: progress_area().clone(), sink: io::stderr() }
}

/// Writes through a progress area: the bars are cleared, the bytes written, the bars redrawn.
#[derive(Debug)]
pub struct LogWriter<W> {
    area: MultiProgress,
    sink: W,
}

impl<W: Write> Write for LogWriter<W> {
    fn write(&mut self, bytes: &[u8]) -> io::Result<usize> {
        let sink = &mut self.sink;
        self.area.suspend(|| sink.write_all(bytes))?;
        Ok(bytes.len())
    }

    fn flush(&mut self) -> io::Result<()> {
        self.sink.flush()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::sync::{Arc, Mutex};

    /// A terminal that keeps what was put on it, in order: text, and `<clear>` where a line
    /// was cleared (the cursor then at its start).
    #[derive(Debug, Clone, Default)]
    struct Transcript(Arc<Mutex<String>>);

    impl Transcript {
        fn push(&self, text: &str) {
            self.0.lock().unwrap().push_str(text);
        }
        fn text(&self) -> String {
            self.0.lock().unwrap().clone()
        }
    }

    impl indicatif::TermLike for Transcript {
        fn width(&self) -> u16 {
            80
        }
        fn move_cursor_up(&self, _: usize) -> io::Result<()> {
            Ok(())
        }
        fn move_cursor_down(&self, _: usize) -> io::Result<()> {
            Ok(())
        }
        fn move_cursor_right(&self, _: usize) -> io::Result<()> {
            Ok(())
        }
        fn move_cursor_left(&self, _: usize) -> io::Result<()> {
            Ok(())
        }
        fn write_line(&self, line: &str) -> io::Result<()> {
            self.push(line);
            self.push("\n");
            Ok(())
        }
        fn write_str(&self, text: &str) -> io::Result<()> {
            self.push(text);
            Ok(())
        }
        fn clear_line(&self) -> io::Result<()> {
            self.push("<clear>");
            Ok(())
        }
        fn flush(&self) -> io::Result<()> {
            Ok(())
        }
    }

    impl Write for Transcript {
        fn write(&mut self, bytes: &[u8]) -> io::Result<usize> {
            self.push(std::str::from_utf8(bytes).unwrap());
            Ok(bytes.len())
        }
        fn flush(&mut self) -> io::Result<()> {
            Ok(())
        }
    }

    #[test]
    fn a_log_line_is_printed_whole_with_the_bar_off_the_screen_and_the_bar_comes_back() {
        let screen = Transcript::default();
        let area = MultiProgress::with_draw_target(ProgressDrawTarget::term_like(Box::new(screen.clone())));
        let bar = area.add(ProgressBar::new(3));
        bar.set_style(ProgressStyle::with_template("BAR {pos}/{len}").unwrap());
        bar.set_position(1);
        bar.tick();
        let mut log = LogWriter { area: area.clone(), sink: screen.clone() };
        log.write_all(b"WARN safe stop: heartbeat lost\n").unwrap();
        bar.set_position(2);
        bar.tick();

        let text = screen.text();
        let line = text.find("WARN safe stop").expect("the log line reached the terminal");
        let before = &text[..line];
        let after = &text[line..];
        assert!(before.contains("BAR 1/3"), "the bar was drawn first: {text:?}");
        // The bar's line was cleared right before the log line: it starts a line of its own.
        assert!(before.ends_with("<clear>"), "the log line starts a line of its own: {text:?}");
        assert!(after.starts_with("WARN safe stop: heartbeat lost\n"), "whole: {text:?}");
        assert!(after.contains("BAR"), "the bar is drawn again after the line: {text:?}");
    }

    #[test]
    fn with_the_bars_hidden_a_log_line_is_written_as_it_is() {
        let area = MultiProgress::with_draw_target(ProgressDrawTarget::hidden());
        let screen = Transcript::default();
        let mut log = LogWriter { area, sink: screen.clone() };
        log.write_all(b"WARN lost\n").unwrap();
        assert_eq!(screen.text(), "WARN lost\n");
    }
}

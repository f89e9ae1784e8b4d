//! `convoy ctl status NAME --watch`: the status asked for again each second. At a terminal
//! a full-screen view redrawn in place (q, Esc or Ctrl-C leaves); otherwise (a pipe, a
//! log) one line per second, so that `--watch | tee` makes a plain time series.
use std::io::{IsTerminal, Write};
use std::time::{Duration, Instant};

use crossterm::event::{self, Event, KeyCode, KeyEventKind, KeyModifiers};
use serde_json::Value;

use super::drive::{terminal_input, Input, Screen};
use super::{emit, Failure};

const EVERY: Duration = Duration::from_secs(1);

/// Asks `fetch` each second until the operator leaves (or, not at a terminal, until the
/// status cannot be had: the convoy stopped, the daemon went away: its error is returned).
pub fn run(
    mut fetch: impl FnMut() -> Result<Value, Failure>,
    screen_text: impl Fn(&Value) -> String,
    line: impl Fn(&Value) -> String,
) -> Result<(), Failure> {
    if !std::io::stdout().is_terminal() {
        loop {
            let started = Instant::now();
            emit(&format!("{}\n", line(&fetch()?)));
            let _ = std::io::stdout().flush();
            std::thread::sleep(EVERY.saturating_sub(started.elapsed()));
        }
    }
    let screen =
        Screen::open().map_err(|e| Failure::Runtime(anyhow::anyhow!("the terminal: {e}")))?;
    loop {
        let started = Instant::now();
        let text = match fetch() {
            Ok(v) => screen_text(&v),
            // Shown, not fatal: the daemon may come back, and the operator decides.
            Err(Failure::BadInput(e) | Failure::Runtime(e)) => format!("error: {e:#}\n"),
        };
        let mut lines: Vec<String> = text.lines().map(str::to_string).collect();
        lines.push(String::new());
        lines.push(format!(
            "every {} s, {} -- q quits",
            EVERY.as_secs(),
            utc_clock()
        ));
        screen
            .draw(&lines)
            .map_err(|e| Failure::Runtime(anyhow::anyhow!("the terminal: {e}")))?;
        while let Some(left) = EVERY.checked_sub(started.elapsed()) {
            // The wait is ours, not crossterm's, which never returns on a terminal that
            // has hung up (it reads end-of-file forever): then the view ends.
            match terminal_input(left) {
                Input::None => break,
                Input::HungUp => return Ok(()),
                Input::Ready => {}
            }
            if !event::poll(Duration::ZERO)
                .map_err(|e| Failure::Runtime(anyhow::anyhow!("the terminal: {e}")))?
            {
                continue;
            }
            if let Ok(Event::Key(k)) = event::read() {
                let ctrl_c =
                    k.modifiers.contains(KeyModifiers::CONTROL) && k.code == KeyCode::Char('c');
                if k.kind != KeyEventKind::Release
                    && (ctrl_c || matches!(k.code, KeyCode::Char('q') | KeyCode::Esc))
                {
                    return Ok(());
                }
            }
        }
    }
}

/// Seconds since the epoch, as HH:MM:SS UTC (the view's clock: it moves each redraw).
fn utc_clock() -> String {
    let s = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_secs());
    format!(
        "{:02}:{:02}:{:02} UTC",
        (s / 3600) % 24,
        (s / 60) % 60,
        s % 60
    )
}

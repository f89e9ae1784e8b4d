//! `convoy drive ROVER [CONFIG]`: a terminal at the wheel of one rover of a running
//! simulator, over the same protocol as any client (the keys and the view are `crate::drive`).
use std::io::{IsTerminal, Write};
use std::net::SocketAddr;
use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use crossterm::event::{self, Event, KeyCode, KeyEvent, KeyEventKind, KeyModifiers};
use crossterm::{cursor, queue, style, terminal};

use super::{bad, runtime, validate, Failure};
use crate::config::{Config, RoverId};
use crate::control::Command;
use crate::drive::{nearest, Key, Stick, View};
use crate::link::{Link, LinkError};
use crate::supervisor::set_power;
use crate::wire::{Action, Request};

/// How long a connection attempt to the simulator may take at start.
const CONNECT_FOR: Duration = Duration::from_secs(5);

/// `convoy drive`, validated.
pub struct DriveJob {
    cfg: Config,
    rover: RoverId,
}

impl DriveJob {
    pub fn new(rover: String, config: Option<PathBuf>) -> Result<Self, Failure> {
        let path = validate::config_path(config)?;
        let cfg = validate::load(&path)?;
        let Some(spec) = cfg.topology.by_name(&rover) else {
            return Err(bad(format!(
                "no rover named {rover:?} in {}: it has {}",
                path.display(),
                cfg.topology.names()
            )));
        };
        if cfg.topology.rovers.iter().any(|r| r.port == 0) {
            return Err(bad(format!(
                "{} gives a rover port 0: drive needs the running simulator's ports \
                 (use the config `convoy sim` was started with)",
                path.display()
            )));
        }
        Ok(DriveJob {
            rover: spec.id,
            cfg,
        })
    }

    pub fn run(self) -> Result<(), Failure> {
        if !std::io::stdin().is_terminal() || !std::io::stdout().is_terminal() {
            return Err(bad("convoy drive needs a terminal (it reads arrow keys)"));
        }
        let shutdown = quit_signals()?;
        let mut wheel = Wheel::connect(&self.cfg, self.rover).map_err(runtime(format!(
            "cannot reach the simulator for {}",
            self.cfg.topology.get(self.rover).name
        )))?;
        let screen = Screen::open().map_err(runtime("cannot set up the terminal"))?;
        let result = drive(&mut wheel, &screen, &shutdown, self.cfg.control.period_s);
        // Whatever ended the loop, the rover is left standing.
        let _ = wheel.command(Command::STOP);
        drop(screen);
        result.map_err(runtime("terminal"))
    }
}

/// SIGHUP, SIGINT and SIGTERM each only end the loop, so that the rover is always sent its
/// stop: a terminal that hangs up sends SIGHUP more than once (the kernel to the foreground
/// group, tmux to its panes), and the daemon's handler exits at once on a second signal.
/// (In raw mode Ctrl-C is a key, not a signal.)
fn quit_signals() -> Result<std::sync::Arc<AtomicBool>, Failure> {
    use signal_hook::consts::{SIGHUP, SIGINT, SIGTERM};
    let flag = std::sync::Arc::new(AtomicBool::new(false));
    for sig in [SIGHUP, SIGINT, SIGTERM] {
        signal_hook::flag::register(sig, std::sync::Arc::clone(&flag))
            .map_err(runtime("cannot install the signal handler"))?;
    }
    Ok(flag)
}

/// The loop: keys in, one command and one view per control period.
fn drive(
    wheel: &mut Wheel,
    screen: &Screen,
    shutdown: &AtomicBool,
    period_s: f64,
) -> std::io::Result<()> {
    let period = Duration::from_secs_f64(period_s);
    let mut stick = Stick::default();
    let mut next = Instant::now();
    while !shutdown.load(Ordering::SeqCst) {
        let view = wheel.tick(stick.command());
        screen.draw(&view.lines())?;
        next += period;
        // Keys until the next tick; a burst of presses all count.
        loop {
            let left = next.saturating_duration_since(Instant::now());
            // Waited on here, not in crossterm: on a terminal that has hung up (its window
            // closed, its tmux server killed) crossterm's poll reads end-of-file forever
            // and never returns, and the rover would go on at the last powers it was given.
            match terminal_input(left) {
                Input::None => break,
                Input::HungUp => {
                    tracing::warn!("the terminal hung up: the rover is stopped");
                    return Ok(());
                }
                Input::Ready => {}
            }
            if !event::poll(Duration::ZERO)? {
                continue;
            }
            if let Event::Key(k) = event::read()? {
                match key_of(k).map(|key| stick.on_key(key)) {
                    Some(Some(s)) => stick = s,
                    Some(None) => return Ok(()),
                    None => {}
                }
            }
        }
        if Instant::now() > next + period {
            next = Instant::now();
        }
    }
    Ok(())
}

/// What the terminal has for us within a wait.
pub(super) enum Input {
    None,
    Ready,
    HungUp,
}

/// Waits up to `within` for the terminal (standard input) to have bytes, or to hang up.
pub(super) fn terminal_input(within: Duration) -> Input {
    let mut fd = libc::pollfd {
        fd: libc::STDIN_FILENO,
        events: libc::POLLIN,
        revents: 0,
    };
    let ms = libc::c_int::try_from(within.as_millis()).unwrap_or(libc::c_int::MAX);
    // SAFETY: one valid pollfd, its count 1, for the duration of the call.
    let n = unsafe { libc::poll(&mut fd, 1, ms) };
    if n < 0 {
        // Interrupted by a signal: the caller's loop looks at its flags and waits again.
        return Input::None;
    }
    if fd.revents & (libc::POLLHUP | libc::POLLERR | libc::POLLNVAL) != 0 {
        Input::HungUp
    } else if fd.revents & libc::POLLIN != 0 {
        Input::Ready
    } else {
        Input::None
    }
}

/// The driver's keys: arrows (or WASD), space stops, q / Esc / Ctrl-C quit.
fn key_of(k: KeyEvent) -> Option<Key> {
    if k.kind == KeyEventKind::Release {
        return None;
    }
    match k.code {
        KeyCode::Char('c') if k.modifiers.contains(KeyModifiers::CONTROL) => Some(Key::Quit),
        KeyCode::Up | KeyCode::Char('w') => Some(Key::Faster),
        KeyCode::Down | KeyCode::Char('s') => Some(Key::Slower),
        KeyCode::Left | KeyCode::Char('a') => Some(Key::Left),
        KeyCode::Right | KeyCode::Char('d') => Some(Key::Right),
        KeyCode::Char(' ') => Some(Key::Stop),
        KeyCode::Char('q') | KeyCode::Esc => Some(Key::Quit),
        _ => None,
    }
}

/// The raw-mode alternate screen, restored when dropped (also on an error or a panic);
/// `ctl status --watch` draws on it too.
pub(super) struct Screen;

impl Screen {
    pub(super) fn open() -> std::io::Result<Screen> {
        terminal::enable_raw_mode()?;
        let mut out = std::io::stdout();
        if let Err(e) =
            queue!(out, terminal::EnterAlternateScreen, cursor::Hide).and_then(|()| out.flush())
        {
            let _ = terminal::disable_raw_mode();
            return Err(e);
        }
        Ok(Screen)
    }

    pub(super) fn draw(&self, lines: &[String]) -> std::io::Result<()> {
        let mut out = std::io::stdout().lock();
        queue!(out, terminal::Clear(terminal::ClearType::All))?;
        for (row, line) in lines.iter().enumerate() {
            let row = u16::try_from(row).unwrap_or(u16::MAX);
            queue!(out, cursor::MoveTo(0, row), style::Print(line))?;
        }
        out.flush()
    }
}

impl Drop for Screen {
    fn drop(&mut self) {
        let mut out = std::io::stdout();
        let _ = queue!(out, cursor::Show, terminal::LeaveAlternateScreen);
        let _ = out.flush();
        let _ = terminal::disable_raw_mode();
    }
}

/// The sockets: one per distinct simulator channel, the driven rover's first.
struct Wheel {
    name: String,
    links: Vec<Link>,
    /// Others: name, which link serves it, its GPS request.
    others: Vec<(String, usize, Request)>,
    gps: Request,
    compass: Request,
    /// The last fix and when it came, for the speed.
    last_fix: Option<(f64, f64, Instant)>,
}

impl Wheel {
    fn connect(cfg: &Config, id: RoverId) -> Result<Wheel, LinkError> {
        let name = cfg.topology.get(id).name.clone();
        let connect = |addr: SocketAddr| {
            Link::connect(
                addr,
                cfg.daemon.io_timeout,
                cfg.simulator.min_message_gap,
                CONNECT_FOR,
            )
        };
        let own = SocketAddr::new(cfg.simulator.host, cfg.topology.get(id).port);
        let mut addrs = vec![own];
        let mut links = vec![connect(own)?];
        let mut others = Vec::new();
        for r in cfg.topology.rovers.iter().filter(|r| r.id != id) {
            let addr = SocketAddr::new(cfg.simulator.host, r.port);
            let i = match addrs.iter().position(|a| *a == addr) {
                Some(i) => i,
                None => {
                    links.push(connect(addr)?);
                    addrs.push(addr);
                    addrs.len() - 1
                }
            };
            others.push((
                r.name.clone(),
                i,
                Request::call(r.name.clone(), Action::Gps),
            ));
        }
        Ok(Wheel {
            gps: Request::call(name.clone(), Action::Gps),
            compass: Request::call(name.clone(), Action::GetCompass),
            name,
            links,
            others,
            last_fix: None,
        })
    }

    fn command(&mut self, c: Command) -> Result<(), LinkError> {
        self.links[0].send(&set_power(&self.name, c))
    }

    /// Sends the command, then reads what the view shows. A failed exchange shows as
    /// trouble on the screen; the next tick tries again.
    fn tick(&mut self, c: Command) -> View {
        let mut view = View {
            rover: self.name.clone(),
            speed: None,
            heading_deg: None,
            command: c,
            nearest: None,
            trouble: None,
        };
        if let Err(e) = self.read(c, &mut view) {
            view.trouble = Some(e.to_string());
        }
        view
    }

    fn read(&mut self, c: Command, view: &mut View) -> Result<(), LinkError> {
        self.command(c)?;
        let own = self.links[0].request(&self.gps)?;
        let heading = self.links[0].request(&self.compass)?;
        view.heading_deg = heading.values.first().copied();
        let (Some(&x), Some(&z)) = (own.values.first(), own.values.get(1)) else {
            return Ok(());
        };
        let now = Instant::now();
        if let Some((px, pz, at)) = self.last_fix {
            let dt = now.duration_since(at).as_secs_f64();
            if dt > 0.0 {
                view.speed = Some((x - px).hypot(z - pz) / dt);
            }
        }
        self.last_fix = Some((x, z, now));
        let mut seen = Vec::with_capacity(self.others.len());
        for (name, link, req) in &self.others {
            let r = self.links[*link].request(req)?;
            if let (Some(&ox), Some(&oz)) = (r.values.first(), r.values.get(1)) {
                seen.push((name.as_str(), ox, oz));
            }
        }
        view.nearest = nearest(x, z, seen);
        Ok(())
    }
}

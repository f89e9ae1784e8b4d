//! A human at the wheel: the pure part of `convoy drive` (keys to wheel powers, and the
//! status line), with the terminal and the socket in `cli::drive`.
use crate::control::Command;

/// Power added per key press, out of 100.
pub const THROTTLE_STEP: i32 = 10;
/// Wheel difference added per key press (each wheel moves by half of it).
pub const STEER_STEP: i32 = 10;

/// What the driver asked for, as a key maps it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Key {
    Faster,
    Slower,
    Left,
    Right,
    Stop,
    Quit,
}

/// The driver's stick: a forward power and a steer, both in [-100, 100].
///
/// Powers follow a car's habit rather than a tank's: the steer is kept while the throttle
/// changes, and a stop (space) clears both, so the rover is never left turning on the spot
/// by a forgotten steer.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Stick {
    pub throttle: i32,
    /// Positive turns right (clockwise, as the compass counts).
    pub steer: i32,
}

impl Stick {
    /// The stick after one key; `None` when the key quits.
    pub fn on_key(self, key: Key) -> Option<Stick> {
        let clamp = |v: i32| v.clamp(-100, 100);
        let next = match key {
            Key::Faster => Stick {
                throttle: clamp(self.throttle + THROTTLE_STEP),
                ..self
            },
            Key::Slower => Stick {
                throttle: clamp(self.throttle - THROTTLE_STEP),
                ..self
            },
            Key::Left => Stick {
                steer: clamp(self.steer - STEER_STEP),
                ..self
            },
            Key::Right => Stick {
                steer: clamp(self.steer + STEER_STEP),
                ..self
            },
            Key::Stop => Stick::default(),
            Key::Quit => return None,
        };
        Some(next)
    }

    /// Wheel powers: the left wheel faster turns the rover right. Each wheel stays within
    /// [-100, 100]; at full throttle a steer slows the inner wheel rather than being lost.
    pub fn command(self) -> Command {
        let half = self.steer / 2;
        let (mut l, mut r) = (self.throttle + half, self.throttle - half);
        let over = l.max(r) - 100;
        if over > 0 {
            l -= over;
            r -= over;
        }
        let under = -100 - l.min(r);
        if under > 0 {
            l += under;
            r += under;
        }
        Command::power(l.clamp(-100, 100), r.clamp(-100, 100))
    }
}

/// What the status line shows of one moment.
#[derive(Debug, Clone, PartialEq)]
pub struct View {
    pub rover: String,
    /// Units per second, from successive GPS fixes; `None` before the second fix.
    pub speed: Option<f64>,
    pub heading_deg: Option<f64>,
    pub command: Command,
    /// The nearest other rover and its distance, if any answered.
    pub nearest: Option<(String, f64)>,
    /// The last error talking to the simulator, if the last exchange failed.
    pub trouble: Option<String>,
}

impl View {
    /// The lines drawn on the terminal, top to bottom.
    pub fn lines(&self) -> Vec<String> {
        let num = |v: Option<f64>, unit: &str| match v {
            Some(v) => format!("{v:.2}{unit}"),
            None => "-".to_string(),
        };
        let nearest = match &self.nearest {
            Some((name, d)) => format!("{name} at {d:.1} u"),
            None => "none seen".to_string(),
        };
        let mut lines = vec![
            format!("convoy drive: {}", self.rover),
            format!(
                "speed {}  heading {}  power L {} R {}",
                num(self.speed, " u/s"),
                num(self.heading_deg, " deg"),
                self.command.left,
                self.command.right
            ),
            format!("nearest rover: {nearest}"),
            "keys: up/down speed, left/right turn, space stop, q quit".to_string(),
        ];
        if let Some(t) = &self.trouble {
            lines.push(format!("simulator: {t}"));
        }
        lines
    }
}

/// The nearest of `others` (name, x, z) to (x, z).
pub fn nearest<'a>(
    x: f64,
    z: f64,
    others: impl IntoIterator<Item = (&'a str, f64, f64)>,
) -> Option<(String, f64)> {
    others
        .into_iter()
        .map(|(n, ox, oz)| (n, (ox - x).hypot(oz - z)))
        .filter(|(_, d)| d.is_finite())
        .min_by(|a, b| a.1.total_cmp(&b.1))
        .map(|(n, d)| (n.to_string(), d))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn after(keys: &[Key]) -> Stick {
        keys.iter()
            .try_fold(Stick::default(), |s, k| s.on_key(*k))
            .expect("no quit in these keys")
    }

    #[test]
    fn up_drives_straight_and_space_stops() {
        let s = after(&[Key::Faster, Key::Faster, Key::Faster]);
        assert_eq!(s.command(), Command::power(30, 30));
        let s = after(&[Key::Faster, Key::Right, Key::Stop]);
        assert_eq!(s.command(), Command::STOP);
    }

    #[test]
    fn right_makes_the_left_wheel_faster() {
        let c = after(&[Key::Faster, Key::Faster, Key::Right, Key::Right]).command();
        assert!(c.left > c.right, "{c:?}");
        let c = after(&[Key::Faster, Key::Left]).command();
        assert!(c.left < c.right, "{c:?}");
    }

    #[test]
    fn full_throttle_keeps_the_turn_and_the_limits() {
        let mut keys = vec![Key::Faster; 15];
        keys.extend([Key::Right; 3]);
        let c = after(&keys).command();
        assert_eq!(c, Command::power(100, 70));
        let mut keys = vec![Key::Slower; 15];
        keys.extend([Key::Left; 30]);
        assert_eq!(after(&keys).command(), Command::power(-100, 0));
    }

    #[test]
    fn q_quits() {
        assert_eq!(Stick::default().on_key(Key::Quit), None);
    }

    #[test]
    fn the_nearest_rover_is_the_closest_one() {
        let n = nearest(
            0.0,
            0.0,
            [("A", 3.0, 4.0), ("B", 1.0, 1.0), ("C", f64::NAN, 0.0)],
        );
        assert_eq!(n.map(|(n, _)| n), Some("B".to_string()));
        assert_eq!(nearest(0.0, 0.0, []), None);
    }

    #[test]
    fn the_view_names_what_it_shows() {
        let v = View {
            rover: "Rover".into(),
            speed: Some(1.234),
            heading_deg: None,
            command: Command::power(20, 10),
            nearest: Some(("Leader".into(), 12.34)),
            trouble: None,
        };
        let text = v.lines().join("\n");
        assert!(text.contains("speed 1.23 u/s"), "{text}");
        assert!(text.contains("heading -"), "{text}");
        assert!(text.contains("power L 20 R 10"), "{text}");
        assert!(text.contains("Leader at 12.3 u"), "{text}");
    }
}

//! The SimGen messages themselves: requests, replies and actions, how they parse from one
//! line of text and how they format back to exactly the bytes SimGen expects.

use std::fmt;

/// A line longer than this many bytes (not counting its `\n` or a trailing `\r`) is rejected.
///
/// Real messages are well under 100 bytes; the limit only exists so that a peer that never
/// sends a newline cannot make us buffer without bound.
pub const MAX_LINE_BYTES: usize = 4096;

/// The instance that lockstep `step(n)` requests are addressed to.
pub const WORLD_INSTANCE: &str = "World";

/// How much of the offending text an error quotes: enough to recognise the message in a
/// log, not so much that one hostile line floods it.
const SNIPPET_CHARS: usize = 48;

/// Why a line is not a valid message. Every variant is cheap to match on, and those that
/// carry text carry at most a short prefix of it.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum WireError {
    #[error("empty line")]
    Empty,
    #[error("no comma between instance and message in {0:?}")]
    NoComma(String),
    #[error("empty instance name in {0:?}")]
    EmptyInstance(String),
    #[error("bad instance name {0:?} (only ASCII letters, digits, '_' and '-' are allowed)")]
    BadInstance(String),
    #[error("expected `action(args)` with nothing after ')', got {0:?}")]
    NoParenthesis(String),
    #[error("unknown action {0:?}")]
    UnknownAction(String),
    #[error("{action}() takes {expected} argument(s), got {got}")]
    WrongArity {
        action: &'static str,
        expected: usize,
        got: usize,
    },
    #[error("bad number {0:?}")]
    BadNumber(String),
    #[error("non-finite number {0:?}")]
    NonFinite(String),
    #[error("reply does not end with ';': {0:?}")]
    MissingSemicolon(String),
    #[error("line exceeds {max} bytes ({len} bytes seen)", max = MAX_LINE_BYTES)]
    TooLong { len: usize },
    #[error("line is not valid UTF-8: {0:?}")]
    InvalidUtf8(String),
    /// A well-formed reply, but for another instance than the one asked.
    #[error("a reply for another instance: expected {expected}, got {got}")]
    WrongInstance { expected: String, got: String },
}

/// One thing a client asks of an instance.
#[derive(Debug, Clone, PartialEq)]
pub enum Action {
    /// `GPS()`: replies with x then z.
    Gps,
    /// `getCompass()`: replies with the heading in degrees.
    GetCompass,
    /// `Distance()`: replies with the distance from the Leader to its follower.
    Distance,
    /// `setLRPower(l,r)`: no reply.
    SetLrPower { left: f64, right: f64 },
    /// `setForwardPower(p)`: no reply.
    SetForwardPower(f64),
    /// `incrementPower(p)`: no reply.
    IncrementPower(f64),
    /// `break(x)`: braking, under the name the generated rover gives it. No reply.
    Break(f64),
    /// `step(n)`: our lockstep extension, addressed to [`WORLD_INSTANCE`]; replies once
    /// the world has advanced `n >= 1` ticks.
    Step(u32),
    /// `time()`: our lockstep extension, addressed to [`WORLD_INSTANCE`]; replies with the
    /// simulated time. Because a connection's lines are handled in order, its reply also
    /// proves that every earlier line on that connection has been applied.
    Time,
    /// `contacts()`: our extension; replies with how many contacts with other rovers the
    /// instance has been in since the simulator started (Unity has no such action).
    Contacts,
    /// `scan()`: our extension; replies with 8 ranges at 0, 45, ..., 315 degrees clockwise
    /// from the rover's heading to the nearest rock or rover, at most 10 units (Unity has
    /// no such action: a client must work without it).
    Scan,
}

impl Action {
    /// The action's name exactly as it appears on the wire.
    pub fn name(&self) -> &'static str {
        match self {
            Action::Gps => "GPS",
            Action::GetCompass => "getCompass",
            Action::Distance => "Distance",
            Action::SetLrPower { .. } => "setLRPower",
            Action::SetForwardPower(_) => "setForwardPower",
            Action::IncrementPower(_) => "incrementPower",
            Action::Break(_) => "break",
            Action::Step(_) => "step",
            Action::Time => "time",
            Action::Contacts => "contacts",
            Action::Scan => "scan",
        }
    }

    /// Whether the simulation answers this action with a reply line. A client must not
    /// wait for a reply to the others: none will ever come.
    pub fn has_reply(&self) -> bool {
        match self {
            Action::Gps
            | Action::GetCompass
            | Action::Distance
            | Action::Step(_)
            | Action::Time
            | Action::Contacts
            | Action::Scan => true,
            Action::SetLrPower { .. }
            | Action::SetForwardPower(_)
            | Action::IncrementPower(_)
            | Action::Break(_) => false,
        }
    }

    /// Builds an action from its wire name and its (already split and trimmed) arguments.
    fn from_parts(name: &str, args: &[&str]) -> Result<Action, WireError> {
        let (canonical, expected): (&'static str, usize) = match name {
            "GPS" => ("GPS", 0),
            "getCompass" => ("getCompass", 0),
            "Distance" => ("Distance", 0),
            "setLRPower" => ("setLRPower", 2),
            "setForwardPower" => ("setForwardPower", 1),
            "incrementPower" => ("incrementPower", 1),
            "break" => ("break", 1),
            "step" => ("step", 1),
            "time" => ("time", 0),
            "contacts" => ("contacts", 0),
            "scan" => ("scan", 0),
            other => return Err(WireError::UnknownAction(snippet(other))),
        };
        if args.len() != expected {
            return Err(WireError::WrongArity {
                action: canonical,
                expected,
                got: args.len(),
            });
        }
        let action = match canonical {
            "GPS" => Action::Gps,
            "getCompass" => Action::GetCompass,
            "Distance" => Action::Distance,
            "setLRPower" => Action::SetLrPower {
                left: parse_number(args[0])?,
                right: parse_number(args[1])?,
            },
            "setForwardPower" => Action::SetForwardPower(parse_number(args[0])?),
            "incrementPower" => Action::IncrementPower(parse_number(args[0])?),
            "break" => Action::Break(parse_number(args[0])?),
            "time" => Action::Time,
            "contacts" => Action::Contacts,
            "scan" => Action::Scan,
            _ => Action::Step(parse_step_count(args[0])?),
        };
        Ok(action)
    }
}

impl fmt::Display for Action {
    /// `name(args)`, the part of a request after the instance's comma.
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let name = self.name();
        match self {
            Action::Gps
            | Action::GetCompass
            | Action::Distance
            | Action::Time
            | Action::Contacts
            | Action::Scan => {
                write!(f, "{name}()")
            }
            Action::SetLrPower { left, right } => {
                write!(f, "{name}({},{})", Number(*left), Number(*right))
            }
            Action::SetForwardPower(p) | Action::IncrementPower(p) | Action::Break(p) => {
                write!(f, "{name}({})", Number(*p))
            }
            Action::Step(n) => write!(f, "{name}({n})"),
        }
    }
}

/// One line from a client to the simulation.
#[derive(Debug, Clone, PartialEq)]
pub enum Request {
    /// `ready`: starts the Leader's random drive.
    Ready,
    /// `Instance,action(args)`.
    Call { instance: String, action: Action },
}

impl Request {
    /// Parses one line (without its newline; trailing whitespace is ignored).
    pub fn parse(line: &str) -> Result<Request, WireError> {
        let line = line.trim_end();
        if line.is_empty() {
            return Err(WireError::Empty);
        }
        if line == "ready" {
            return Ok(Request::Ready);
        }
        // The first comma ends the instance: later commas belong to the arguments.
        let (instance, call) = line
            .split_once(',')
            .ok_or_else(|| WireError::NoComma(snippet(line)))?;
        check_instance(instance, line)?;

        let bad_shape = || WireError::NoParenthesis(snippet(call));
        let open = call.find('(').ok_or_else(bad_shape)?;
        let close = call[open..].find(')').ok_or_else(bad_shape)? + open;
        // Anything after the first ')' (including a second call) would be silently lost.
        if close + 1 != call.len() {
            return Err(bad_shape());
        }
        let name = &call[..open];
        let inner = &call[open + 1..close];
        let args: Vec<&str> = if inner.trim().is_empty() {
            Vec::new()
        } else {
            inner.split(',').map(str::trim).collect()
        };
        let action = Action::from_parts(name, &args)?;
        Ok(Request::Call {
            instance: instance.to_string(),
            action,
        })
    }

    /// Convenience constructor for a call.
    pub fn call(instance: impl Into<String>, action: Action) -> Request {
        Request::Call {
            instance: instance.into(),
            action,
        }
    }

    /// The request as it goes on the wire, newline included.
    pub fn to_line(&self) -> String {
        format!("{self}\n")
    }
}

impl fmt::Display for Request {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Request::Ready => f.write_str("ready"),
            Request::Call { instance, action } => write!(f, "{instance},{action}"),
        }
    }
}

/// One line from the simulation back to a client: `Instance,v1,...,vn;`.
#[derive(Debug, Clone, PartialEq)]
pub struct Reply {
    pub instance: String,
    pub values: Vec<f64>,
}

impl Reply {
    /// Parses one line (without its newline; trailing whitespace is ignored).
    pub fn parse(line: &str) -> Result<Reply, WireError> {
        let line = line.trim_end();
        if line.is_empty() {
            return Err(WireError::Empty);
        }
        let body = line
            .strip_suffix(';')
            .ok_or_else(|| WireError::MissingSemicolon(snippet(line)))?;
        // "Rover;" has no comma and also no value: both are reported as the missing comma.
        let (instance, payload) = body
            .split_once(',')
            .ok_or_else(|| WireError::NoComma(snippet(line)))?;
        check_instance(instance, line)?;
        let values = payload
            .split(',')
            .map(|v| parse_number(v.trim()))
            .collect::<Result<Vec<f64>, WireError>>()?;
        Ok(Reply {
            instance: instance.to_string(),
            values,
        })
    }

    /// Convenience constructor.
    pub fn new(instance: impl Into<String>, values: Vec<f64>) -> Reply {
        Reply {
            instance: instance.into(),
            values,
        }
    }

    /// The reply as it goes on the wire, newline included.
    pub fn to_line(&self) -> String {
        format!("{self}\n")
    }
}

impl fmt::Display for Reply {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(&self.instance)?;
        for v in &self.values {
            write!(f, ",{}", Number(*v))?;
        }
        f.write_str(";")
    }
}

/// Whether `name` can be used as an instance name on the wire (non-empty ASCII letters,
/// digits, '_' or '-'). Other characters could collide with the separators.
pub fn is_valid_instance(name: &str) -> bool {
    !name.is_empty()
        && name
            .bytes()
            .all(|b| b.is_ascii_alphanumeric() || b == b'_' || b == b'-')
}

fn check_instance(instance: &str, line: &str) -> Result<(), WireError> {
    if instance.is_empty() {
        return Err(WireError::EmptyInstance(snippet(line)));
    }
    if !is_valid_instance(instance) {
        return Err(WireError::BadInstance(snippet(instance)));
    }
    Ok(())
}

/// Parses one trimmed number. Non-finite values are refused here so that a NaN from the
/// network never reaches the control laws or the world.
fn parse_number(arg: &str) -> Result<f64, WireError> {
    let v: f64 = arg
        .parse()
        .map_err(|_| WireError::BadNumber(snippet(arg)))?;
    if !v.is_finite() {
        return Err(WireError::NonFinite(snippet(arg)));
    }
    Ok(v)
}

/// `step(n)` takes any decimal spelling of a positive integer that fits `u32` ("3", "3.0").
fn parse_step_count(arg: &str) -> Result<u32, WireError> {
    let v = parse_number(arg)?;
    // Positive containment: a value outside the range (or with a fraction) fails.
    if v >= 1.0 && v <= f64::from(u32::MAX) && v.fract() == 0.0 {
        Ok(v as u32)
    } else {
        Err(WireError::BadNumber(snippet(arg)))
    }
}

/// Formats a number the way the wire wants it: the shortest text that parses back to the
/// same f64, never an exponent, and "0" for -0.0 so a stopped wheel does not read "-0".
struct Number(f64);

impl fmt::Display for Number {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        if self.0 == 0.0 {
            f.write_str("0")
        } else {
            write!(f, "{}", self.0)
        }
    }
}

/// A prefix of `text` short enough to put in an error message.
pub(crate) fn snippet(text: &str) -> String {
    match text.char_indices().nth(SNIPPET_CHARS) {
        Some((cut, _)) => format!("{}...", &text[..cut]),
        None => text.to_string(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn call(instance: &str, action: Action) -> Request {
        Request::call(instance, action)
    }

    fn assert_round_trip(request: Request, line: &str) {
        assert_eq!(request.to_string(), line);
        assert_eq!(request.to_line(), format!("{line}\n"));
        assert_eq!(Request::parse(line), Ok(request));
    }

    #[test]
    fn every_action_round_trips() {
        assert_round_trip(call("Rover", Action::Gps), "Rover,GPS()");
        assert_round_trip(call("Leader", Action::Gps), "Leader,GPS()");
        assert_round_trip(call("Rover", Action::GetCompass), "Rover,getCompass()");
        assert_round_trip(call("Leader", Action::Distance), "Leader,Distance()");
        assert_round_trip(
            call(
                "Rover",
                Action::SetLrPower {
                    left: 100.0,
                    right: -100.0,
                },
            ),
            "Rover,setLRPower(100,-100)",
        );
        assert_round_trip(
            call("Follower2", Action::SetForwardPower(50.0)),
            "Follower2,setForwardPower(50)",
        );
        assert_round_trip(
            call("Rover", Action::IncrementPower(5.0)),
            "Rover,incrementPower(5)",
        );
        assert_round_trip(call("Rover", Action::Break(30.0)), "Rover,break(30)");
        assert_round_trip(call("World", Action::Step(1)), "World,step(1)");
        assert_round_trip(call("World", Action::Time), "World,time()");
        assert_round_trip(call("Rover", Action::Contacts), "Rover,contacts()");
        assert_round_trip(call("Rover", Action::Scan), "Rover,scan()");
        assert_round_trip(
            call("World", Action::Step(u32::MAX)),
            "World,step(4294967295)",
        );
        assert_round_trip(
            call("my_rover-7", Action::Break(12.5)),
            "my_rover-7,break(12.5)",
        );
    }

    #[test]
    fn action_names_and_replies() {
        let cases = [
            (Action::Gps, "GPS", true),
            (Action::GetCompass, "getCompass", true),
            (Action::Distance, "Distance", true),
            (
                Action::SetLrPower {
                    left: 1.0,
                    right: 2.0,
                },
                "setLRPower",
                false,
            ),
            (Action::SetForwardPower(1.0), "setForwardPower", false),
            (Action::IncrementPower(1.0), "incrementPower", false),
            (Action::Break(1.0), "break", false),
            (Action::Step(3), "step", true),
            (Action::Time, "time", true),
            (Action::Contacts, "contacts", true),
            (Action::Scan, "scan", true),
        ];
        for (action, name, has_reply) in cases {
            assert_eq!(action.name(), name);
            assert_eq!(action.has_reply(), has_reply, "{name}");
        }
    }

    #[test]
    fn ready_is_exact_and_case_sensitive() {
        assert_eq!(Request::parse("ready"), Ok(Request::Ready));
        assert_eq!(Request::parse("ready \t"), Ok(Request::Ready));
        assert_eq!(Request::Ready.to_string(), "ready");
        assert_eq!(Request::Ready.to_line(), "ready\n");
        assert_eq!(
            Request::parse("Ready"),
            Err(WireError::NoComma("Ready".into()))
        );
        assert_eq!(
            Request::parse(" ready"),
            Err(WireError::NoComma(" ready".into()))
        );
    }

    #[test]
    fn arguments_are_trimmed_and_trailing_whitespace_ignored() {
        assert_eq!(
            Request::parse("Rover,setLRPower( 10 , -2.5 )\r"),
            Ok(call(
                "Rover",
                Action::SetLrPower {
                    left: 10.0,
                    right: -2.5
                }
            ))
        );
        assert_eq!(
            Request::parse("Rover,GPS( )"),
            Ok(call("Rover", Action::Gps))
        );
        assert_eq!(
            Request::parse("World,step(3.0)"),
            Ok(call("World", Action::Step(3)))
        );
    }

    #[test]
    fn empty_line_is_rejected() {
        assert_eq!(Request::parse(""), Err(WireError::Empty));
        assert_eq!(Request::parse("  \r"), Err(WireError::Empty));
        assert_eq!(Reply::parse(""), Err(WireError::Empty));
    }

    #[test]
    fn missing_comma_is_rejected() {
        assert_eq!(
            Request::parse("RoverGPS()"),
            Err(WireError::NoComma("RoverGPS()".into()))
        );
    }

    #[test]
    fn empty_or_bad_instance_is_rejected() {
        assert_eq!(
            Request::parse(",GPS()"),
            Err(WireError::EmptyInstance(",GPS()".into()))
        );
        assert_eq!(
            Request::parse("Ro ver,GPS()"),
            Err(WireError::BadInstance("Ro ver".into()))
        );
        assert_eq!(
            Request::parse("Rövér,GPS()"),
            Err(WireError::BadInstance("Rövér".into()))
        );
        assert_eq!(
            Reply::parse(",1;"),
            Err(WireError::EmptyInstance(",1;".into()))
        );
        assert_eq!(
            Reply::parse("a;b,1;"),
            Err(WireError::BadInstance("a;b".into()))
        );
        assert!(is_valid_instance("Follower_2-a"));
        assert!(!is_valid_instance(""));
        assert!(!is_valid_instance("a.b"));
    }

    #[test]
    fn missing_parenthesis_or_trailing_text_is_rejected() {
        for (line, quoted) in [
            ("Rover,GPS", "GPS"),
            ("Rover,GPS(", "GPS("),
            ("Rover,GPS)", "GPS)"),
            ("Rover,GPS()x", "GPS()x"),
            ("Rover,GPS() ;", "GPS() ;"),
            ("Rover,break(1)(2)", "break(1)(2)"),
            ("Rover,GPS())", "GPS())"),
        ] {
            assert_eq!(
                Request::parse(line),
                Err(WireError::NoParenthesis(quoted.into())),
                "{line}"
            );
        }
    }

    #[test]
    fn unknown_action_is_rejected() {
        assert_eq!(
            Request::parse("Rover,gps()"),
            Err(WireError::UnknownAction("gps".into()))
        );
        assert_eq!(
            Request::parse("Rover,brake(3)"),
            Err(WireError::UnknownAction("brake".into()))
        );
        assert_eq!(
            Request::parse("Rover, GPS()"),
            Err(WireError::UnknownAction(" GPS".into()))
        );
        assert_eq!(
            Request::parse("Rover,()"),
            Err(WireError::UnknownAction("".into()))
        );
    }

    #[test]
    fn wrong_arity_is_rejected() {
        let cases = [
            ("Rover,GPS(1)", "GPS", 0, 1),
            ("Rover,Distance(1,2)", "Distance", 0, 2),
            ("Rover,setLRPower(1)", "setLRPower", 2, 1),
            ("Rover,setLRPower(1,2,3)", "setLRPower", 2, 3),
            ("Rover,setForwardPower()", "setForwardPower", 1, 0),
            ("Rover,incrementPower(1,)", "incrementPower", 1, 2),
            ("Rover,break()", "break", 1, 0),
            ("World,step(1,1)", "step", 1, 2),
        ];
        for (line, action, expected, got) in cases {
            assert_eq!(
                Request::parse(line),
                Err(WireError::WrongArity {
                    action,
                    expected,
                    got
                }),
                "{line}"
            );
        }
    }

    #[test]
    fn non_numeric_argument_is_rejected() {
        assert_eq!(
            Request::parse("Rover,setLRPower(10,fast)"),
            Err(WireError::BadNumber("fast".into()))
        );
        assert_eq!(
            Request::parse("Rover,break(1 2)"),
            Err(WireError::BadNumber("1 2".into()))
        );
        assert_eq!(
            Request::parse("Rover,setLRPower(,1)"),
            Err(WireError::BadNumber("".into()))
        );
    }

    #[test]
    fn non_finite_argument_is_rejected() {
        for arg in ["NaN", "nan", "inf", "-inf", "infinity", "1e999", "-1e999"] {
            assert_eq!(
                Request::parse(&format!("Rover,setForwardPower({arg})")),
                Err(WireError::NonFinite(arg.into())),
                "{arg}"
            );
        }
        assert_eq!(
            Request::parse("World,step(NaN)"),
            Err(WireError::NonFinite("NaN".into()))
        );
    }

    #[test]
    fn step_needs_a_positive_u32() {
        for arg in ["0", "-1", "1.5", "4294967296", "1e10", "0.0"] {
            assert_eq!(
                Request::parse(&format!("World,step({arg})")),
                Err(WireError::BadNumber(arg.into())),
                "{arg}"
            );
        }
    }

    #[test]
    fn replies_round_trip() {
        let cases = [
            (Reply::new("Rover", vec![12.5, 40.25]), "Rover,12.5,40.25;"),
            (Reply::new("Rover", vec![87.5]), "Rover,87.5;"),
            (Reply::new("Leader", vec![1.0, 14.96]), "Leader,1,14.96;"),
            (Reply::new("Leader", vec![13.4]), "Leader,13.4;"),
            (Reply::new("World", vec![3.0]), "World,3;"),
            (Reply::new("R", vec![-0.001, 1e-7]), "R,-0.001,0.0000001;"),
        ];
        for (reply, line) in cases {
            assert_eq!(reply.to_string(), line);
            assert_eq!(reply.to_line(), format!("{line}\n"));
            assert_eq!(Reply::parse(line), Ok(reply));
        }
        // The protocol's own example spells 1.0 with a decimal point; it must still parse.
        assert_eq!(
            Reply::parse("Leader,1.0,14.96;\r"),
            Ok(Reply::new("Leader", vec![1.0, 14.96]))
        );
        assert_eq!(
            Reply::parse("Rover, 1 , 2 ;"),
            Ok(Reply::new("Rover", vec![1.0, 2.0]))
        );
    }

    #[test]
    fn reply_without_semicolon_is_rejected() {
        assert_eq!(
            Reply::parse("Rover,12.5,40.25"),
            Err(WireError::MissingSemicolon("Rover,12.5,40.25".into()))
        );
        assert_eq!(
            Reply::parse("Rover,1;x"),
            Err(WireError::MissingSemicolon("Rover,1;x".into()))
        );
    }

    #[test]
    fn reply_without_values_is_rejected() {
        assert_eq!(
            Reply::parse("Rover;"),
            Err(WireError::NoComma("Rover;".into()))
        );
        assert_eq!(
            Reply::parse("Rover,;"),
            Err(WireError::BadNumber("".into()))
        );
        assert_eq!(
            Reply::parse("Rover,1,,2;"),
            Err(WireError::BadNumber("".into()))
        );
    }

    #[test]
    fn reply_with_non_finite_value_is_rejected() {
        assert_eq!(
            Reply::parse("Rover,1,NaN;"),
            Err(WireError::NonFinite("NaN".into()))
        );
        assert_eq!(
            Reply::parse("Rover,inf;"),
            Err(WireError::NonFinite("inf".into()))
        );
        assert_eq!(
            Reply::parse("Rover,1e999;"),
            Err(WireError::NonFinite("1e999".into()))
        );
        assert_eq!(
            Reply::parse("Rover,x;"),
            Err(WireError::BadNumber("x".into()))
        );
    }

    #[test]
    fn negative_zero_prints_as_zero() {
        let r = call(
            "Rover",
            Action::SetLrPower {
                left: -0.0,
                right: 0.0,
            },
        );
        assert_eq!(r.to_string(), "Rover,setLRPower(0,0)");
        assert_eq!(Reply::new("Rover", vec![-0.0]).to_string(), "Rover,0;");
    }

    /// A small deterministic generator so the property test needs no extra crate.
    struct XorShift(u64);

    impl XorShift {
        fn next(&mut self) -> u64 {
            self.0 ^= self.0 << 13;
            self.0 ^= self.0 >> 7;
            self.0 ^= self.0 << 17;
            self.0
        }

        fn finite(&mut self) -> f64 {
            loop {
                let v = match self.next() % 4 {
                    0 => f64::from_bits(self.next()),
                    1 => (self.next() % 201) as f64 - 100.0,
                    2 => (self.next() as f64 / u64::MAX as f64 - 0.5) * 1000.0,
                    _ => [
                        0.0,
                        -0.0,
                        f64::MAX,
                        f64::MIN,
                        f64::MIN_POSITIVE,
                        1e-300,
                        0.1,
                    ][(self.next() % 7) as usize],
                };
                if v.is_finite() {
                    return v;
                }
            }
        }
    }

    #[test]
    fn formatting_then_parsing_is_identity_for_finite_values() {
        let mut rng = XorShift(0x9E37_79B9_7F4A_7C15);
        for _ in 0..5000 {
            let x = rng.finite();
            let action = match rng.next() % 8 {
                0 => Action::Gps,
                1 => Action::GetCompass,
                2 => Action::Distance,
                3 => Action::SetLrPower {
                    left: x,
                    right: rng.finite(),
                },
                4 => Action::SetForwardPower(x),
                5 => Action::IncrementPower(x),
                6 => Action::Break(x),
                _ => Action::Step((rng.next() as u32).max(1)),
            };
            let request = call("Rover", action);
            assert_eq!(Request::parse(&request.to_string()), Ok(request.clone()));

            let values: Vec<f64> = (0..1 + rng.next() % 4).map(|_| rng.finite()).collect();
            let reply = Reply::new("Leader", values);
            assert_eq!(Reply::parse(&reply.to_string()), Ok(reply.clone()));
        }
    }

    #[test]
    fn errors_quote_only_a_prefix_of_long_text() {
        let line = format!("Rover{}", "x".repeat(500));
        let err = Request::parse(&line).unwrap_err();
        let expected = format!("Rover{}...", "x".repeat(SNIPPET_CHARS - 5));
        assert_eq!(err, WireError::NoComma(expected.clone()));
        assert_eq!(
            err.to_string(),
            format!("no comma between instance and message in {expected:?}")
        );
        // Cutting on a char boundary, not a byte boundary, keeps multi-byte text intact.
        assert_eq!(snippet(&"é".repeat(100)), format!("{}...", "é".repeat(48)));
    }

    #[test]
    fn error_messages_read_clearly() {
        assert_eq!(
            WireError::WrongArity {
                action: "setLRPower",
                expected: 2,
                got: 1
            }
            .to_string(),
            "setLRPower() takes 2 argument(s), got 1"
        );
        assert_eq!(
            WireError::TooLong { len: 5000 }.to_string(),
            "line exceeds 4096 bytes (5000 bytes seen)"
        );
        assert_eq!(
            WireError::NonFinite("NaN".into()).to_string(),
            "non-finite number \"NaN\""
        );
    }
}

/// Property tests: no text makes a parser panic, and what parses prints back to text that
/// parses to the same message.
#[cfg(test)]
mod props {
    use super::*;
    use proptest::prelude::*;

    /// Text made mostly of the protocol's own characters, so that it often nearly parses.
    fn near_miss() -> impl Strategy<Value = String> {
        "[A-Za-z0-9_,;(). eE+\\-]{0,48}|(Rover|World|Leader),[A-Za-z]{0,12}\\([0-9eE.,+\\- naNiIfF]{0,24}\\)|(Rover|Leader),[0-9eE.,+\\- naNiIfF]{0,24};"
    }

    fn finite() -> impl Strategy<Value = f64> {
        prop_oneof![
            -100.0f64..100.0,
            any::<f64>().prop_filter("finite", |v| v.is_finite()),
            Just(0.0),
            Just(-0.0),
        ]
    }

    fn action() -> impl Strategy<Value = Action> {
        prop_oneof![
            Just(Action::Gps),
            Just(Action::GetCompass),
            Just(Action::Distance),
            Just(Action::Time),
            Just(Action::Contacts),
            Just(Action::Scan),
            (finite(), finite()).prop_map(|(left, right)| Action::SetLrPower { left, right }),
            finite().prop_map(Action::SetForwardPower),
            finite().prop_map(Action::IncrementPower),
            finite().prop_map(Action::Break),
            (1u32..=u32::MAX).prop_map(Action::Step),
        ]
    }

    proptest! {
        #![proptest_config(crate::proptest_cases::cases(2000, "tests/fixtures/proptest/wire-message.txt"))]

        #[test]
        fn parsers_never_panic_and_reparse_what_they_print(
            text in prop_oneof![any::<String>(), near_miss()],
        ) {
            if let Ok(r) = Request::parse(&text) {
                prop_assert_eq!(Request::parse(&r.to_string()), Ok(r));
            }
            if let Ok(r) = Reply::parse(&text) {
                prop_assert!(r.values.iter().all(|v| v.is_finite()));
                prop_assert_eq!(Reply::parse(&r.to_string()), Ok(r));
            }
        }

        #[test]
        fn every_request_round_trips(instance in "[A-Za-z0-9_-]{1,16}", action in action()) {
            let r = Request::call(instance, action);
            let line = r.to_line();
            prop_assert!(line.ends_with('\n') && !line[..line.len() - 1].contains('\n'));
            prop_assert_eq!(Request::parse(line.trim_end_matches('\n')), Ok(r));
        }

        #[test]
        fn every_reply_round_trips(
            instance in "[A-Za-z0-9_-]{1,16}",
            values in prop::collection::vec(finite(), 1..4),
        ) {
            let r = Reply::new(instance, values);
            prop_assert_eq!(Reply::parse(&r.to_string()), Ok(r));
        }
    }
}

//! One tick's exchange with the simulator, as the Supervisor and the observer see it: the
//! replies checked for shape and range, the failures a tick can end in and the counters
//! they go to, and the wheel command as a request.
use crate::control::Command;
use crate::link::{Link, LinkError};
use crate::record::{Health, RecordError};
use crate::wire::{Action, Reply, Request};

#[derive(Debug, thiserror::Error)]
pub enum TickError {
    #[error(transparent)]
    Link(#[from] LinkError),
    #[error(transparent)]
    Record(#[from] RecordError),
    #[error("reply to {request} has {got} values, expected {expected}")]
    Shape {
        request: &'static str,
        expected: usize,
        got: usize,
    },
    #[error("reply to {request} has a value beyond +-1e9")]
    OutOfRange { request: &'static str },
}

/// Largest magnitude a position or heading from the simulator may have: past it the
/// differences the laws take overflow, so such a reply is a bad one.
const MAX_REPLY_VALUE: f64 = 1e9;

pub(super) fn values<const N: usize>(
    v: &[f64],
    request: &'static str,
) -> Result<[f64; N], TickError> {
    if v.iter().any(|x| x.abs() > MAX_REPLY_VALUE) {
        return Err(TickError::OutOfRange { request });
    }
    v.try_into().map_err(|_| TickError::Shape {
        request,
        expected: N,
        got: v.len(),
    })
}

/// The sample phase with `scan()` (`[safety] scan`): all three requests go out before any
/// reply is read (one round trip, as GPS and compass alone), and the pose's two replies
/// are read first; [`Link::reply`] then takes the scan's, after the pose is published, so
/// a simulator that leaves `scan()` unanswered costs the pose nothing.
pub(super) fn request_pose_and_scan(
    link: &mut Link,
    gps: &Request,
    compass: &Request,
    scan: &Request,
) -> Result<(Reply, Reply), LinkError> {
    link.send(gps)?;
    link.send(compass)?;
    link.send(scan)?;
    let a = link.reply(gps)?;
    let b = link.reply(compass)?;
    Ok((a, b))
}

/// Adds what one tick's exchange went through to a channel's counters.
pub(super) fn count<T>(health: &mut Health, link: &mut Link, result: &Result<T, TickError>) {
    health.bad_replies += link.take_skipped();
    match result {
        Err(TickError::Link(LinkError::Timeout { .. })) => health.timeouts += 1,
        Err(TickError::Shape { .. } | TickError::OutOfRange { .. }) => health.bad_replies += 1,
        _ => {}
    }
}

/// The request that carries a command: `setLRPower(l,r)`, or `break(x)` when the law brakes.
pub fn set_power(name: &str, c: Command) -> Request {
    let action = match c.brake {
        Some(x) => Action::Break(f64::from(x)),
        None => Action::SetLrPower {
            left: f64::from(c.left),
            right: f64::from(c.right),
        },
    };
    Request::call(name.to_string(), action)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn replies_with_absurd_values_are_bad_replies() {
        assert!(values::<2>(&[1.0, 2.0], "GPS()").is_ok());
        assert!(matches!(
            values::<2>(&[1.7e308, 0.0], "GPS()"),
            Err(TickError::OutOfRange { .. })
        ));
        assert!(matches!(
            values::<1>(&[1.0, 2.0], "getCompass()"),
            Err(TickError::Shape { .. })
        ));
    }

    #[test]
    fn a_brake_goes_out_as_break_and_powers_as_set_lr_power() {
        let power = set_power("Rover", Command::power(40, -3)).to_string();
        assert_eq!(power, "Rover,setLRPower(40,-3)");
        let brake = Command {
            brake: Some(73),
            ..Command::STOP
        };
        assert_eq!(set_power("Rover", brake).to_string(), "Rover,break(73)");
        let release = Command {
            brake: Some(0),
            ..Command::STOP
        };
        assert_eq!(set_power("Rover", release).to_string(), "Rover,break(0)");
    }
}

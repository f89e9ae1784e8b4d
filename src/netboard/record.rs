//! A pose on the wire: the board's stamped record in a fixed little-endian layout behind a
//! version byte, so that a receiver can reject what it does not understand.
use crate::board::Pose;

/// The layout's version; a receiver rejects any other.
pub const VERSION: u8 = 1;
/// version, x, z, heading, speed, intent_accel (f64), sampled, published (u64 ns).
pub const LEN: usize = 1 + 5 * 8 + 2 * 8;

/// A pose as it crosses the network: stamps in the sender's Unix-epoch ns, since the
/// hosts' monotonic clocks share no origin.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PoseRecord {
    pub x: f64,
    pub z: f64,
    pub heading_deg: f64,
    pub speed: f64,
    pub intent_accel: f64,
    /// When the pose was sampled, sender's Unix ns.
    pub sampled_unix_ns: u64,
    /// When it was handed to the network, sender's Unix ns (for the latency figure).
    pub published_unix_ns: u64,
}

/// Why a received payload is not a pose.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum DecodeError {
    #[error("{0} bytes, a pose record has {LEN}")]
    Length(usize),
    #[error("layout version {0}, this build reads {VERSION}")]
    Version(u8),
    #[error("a field is not a finite number")]
    NotFinite,
}

impl PoseRecord {
    pub fn of(pose: &Pose, sampled_unix_ns: u64, published_unix_ns: u64) -> Self {
        Self {
            x: pose.x,
            z: pose.z,
            heading_deg: pose.heading_deg,
            speed: pose.speed,
            intent_accel: pose.intent_accel,
            sampled_unix_ns,
            published_unix_ns,
        }
    }

    /// The board's pose, stamped `sampled_ns` in the receiver's run clock.
    pub fn pose(&self, sampled_ns: u64) -> Pose {
        Pose {
            x: self.x,
            z: self.z,
            heading_deg: self.heading_deg,
            speed: self.speed,
            sampled_ns,
            intent_accel: self.intent_accel,
        }
    }

    pub fn encode(&self) -> [u8; LEN] {
        let mut out = [0u8; LEN];
        out[0] = VERSION;
        let words = [
            self.x.to_bits(),
            self.z.to_bits(),
            self.heading_deg.to_bits(),
            self.speed.to_bits(),
            self.intent_accel.to_bits(),
            self.sampled_unix_ns,
            self.published_unix_ns,
        ];
        for (chunk, w) in out[1..].chunks_exact_mut(8).zip(words) {
            chunk.copy_from_slice(&w.to_le_bytes());
        }
        out
    }

    pub fn decode(bytes: &[u8]) -> Result<Self, DecodeError> {
        if bytes.len() != LEN {
            return Err(DecodeError::Length(bytes.len()));
        }
        if bytes[0] != VERSION {
            return Err(DecodeError::Version(bytes[0]));
        }
        let mut w = [0u64; 7];
        for (word, chunk) in w.iter_mut().zip(bytes[1..].chunks_exact(8)) {
            let mut b = [0u8; 8];
            b.copy_from_slice(chunk);
            *word = u64::from_le_bytes(b);
        }
        let f = |i: usize| f64::from_bits(w[i]);
        let r = Self {
            x: f(0),
            z: f(1),
            heading_deg: f(2),
            speed: f(3),
            intent_accel: f(4),
            sampled_unix_ns: w[5],
            published_unix_ns: w[6],
        };
        // A NaN on the board would reach the law: quarantined here.
        if [r.x, r.z, r.heading_deg, r.speed, r.intent_accel]
            .iter()
            .all(|v| v.is_finite())
        {
            Ok(r)
        } else {
            Err(DecodeError::NotFinite)
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sample() -> PoseRecord {
        PoseRecord {
            x: 1.5,
            z: -2.25,
            heading_deg: 359.0,
            speed: 3.0,
            intent_accel: -0.5,
            sampled_unix_ns: 1_700_000_000_123_456_789,
            published_unix_ns: 1_700_000_000_123_999_999,
        }
    }

    #[test]
    fn round_trips_and_is_little_endian() {
        let r = sample();
        let b = r.encode();
        assert_eq!(b.len(), 57);
        assert_eq!(b[0], VERSION);
        assert_eq!(&b[1..9], &1.5f64.to_bits().to_le_bytes());
        assert_eq!(PoseRecord::decode(&b), Ok(r));
    }

    #[test]
    fn rejects_what_it_does_not_understand() {
        let mut b = sample().encode();
        assert_eq!(PoseRecord::decode(&b[..56]), Err(DecodeError::Length(56)));
        assert_eq!(PoseRecord::decode(&[]), Err(DecodeError::Length(0)));
        b[0] = 2;
        assert_eq!(PoseRecord::decode(&b), Err(DecodeError::Version(2)));
        let mut r = sample();
        r.speed = f64::NAN;
        assert_eq!(PoseRecord::decode(&r.encode()), Err(DecodeError::NotFinite));
        r.speed = f64::INFINITY;
        assert_eq!(PoseRecord::decode(&r.encode()), Err(DecodeError::NotFinite));
    }
}

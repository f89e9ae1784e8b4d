//! SimGen's message pacing, opt-in (`[simulator] frame_ms`): each channel answers at most one
//! message per rendered frame.
//!
//! In SimGen every channel's `ChannelController.Update()` routes one queued message per
//! frame (`if (!isContainerEmpty()) route(getMessage())`). A synchronous client therefore
//! pays about a frame per message, and a loop that sends many messages on one socket (the
//! 4-follower convoy: about 16 per iteration at 60 Hz) runs far slower than its sleep says
//! (`docs/calibration.md`). Frames are laid on the wall clock from the simulator's start,
//! `frame / time_scale` long, shared by every channel as Unity's frames are.
use std::collections::HashMap;
use std::time::{Duration, Instant};

use parking_lot::Mutex;

/// The frame clock and, per channel, the last frame that handled one of its messages.
#[derive(Debug)]
pub struct Frames {
    start: Instant,
    /// One frame of wall time.
    frame: Duration,
    last: Mutex<HashMap<u16, u64>>,
}

impl Frames {
    /// Frames of `frame` simulated time at `time_scale`; `None` when `frame` is zero (off).
    pub fn new(frame: Duration, time_scale: f64) -> Option<Frames> {
        (!frame.is_zero()).then(|| Frames {
            start: Instant::now(),
            frame: frame.div_f64(time_scale),
            last: Mutex::new(HashMap::new()),
        })
    }

    /// When a message read from `channel` at `now` is handled: at the first frame after
    /// `now` that has not handled one of that channel's messages yet. Reserves that frame.
    pub fn slot(&self, channel: u16, now: Instant) -> Instant {
        let elapsed = now.saturating_duration_since(self.start).as_secs_f64();
        let next = (elapsed / self.frame.as_secs_f64()).floor() as u64 + 1;
        let mut last = self.last.lock();
        let done = last.entry(channel).or_insert(0);
        let frame = next.max(*done + 1);
        *done = frame;
        self.start + self.frame.mul_f64(frame as f64)
    }

    /// Blocks until the frame that handles the message `channel` has just delivered.
    pub fn wait(&self, channel: u16) {
        let due = self.slot(channel, Instant::now());
        let now = Instant::now();
        if due > now {
            std::thread::sleep(due - now);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn zero_is_off() {
        assert!(Frames::new(Duration::ZERO, 1.0).is_none());
    }

    /// Messages queued at once on one channel take one frame each; another channel is not
    /// held up by them; a message after a quiet spell waits for the next frame only.
    #[test]
    fn one_message_per_frame_per_channel() {
        let f = Frames::new(Duration::from_millis(16), 2.0).unwrap();
        let frame = Duration::from_millis(8);
        let t = f.start + frame.mul_f64(10.5);
        let a: Vec<Instant> = (0..4).map(|_| f.slot(1, t)).collect();
        for (i, s) in a.iter().enumerate() {
            assert_eq!(*s, f.start + frame * (11 + i as u32), "message {i}");
        }
        assert_eq!(f.slot(2, t), f.start + frame * 11);
        let later = f.start + frame.mul_f64(40.2);
        assert_eq!(f.slot(1, later), f.start + frame * 41);
    }

    /// A synchronous client (send, pause 10 ms, read the reply) pays a whole frame per
    /// message once the frame is longer than its pause (16 messages at 16 ms: 0.26 s), and
    /// its pause when the frame is shorter.
    #[test]
    fn a_synchronous_client_pays_a_frame_per_message() {
        let pause = Duration::from_millis(10);
        for (frame_ms, per_ms) in [(16.0, 16.0), (5.0, 10.0)] {
            let f = Frames::new(Duration::from_secs_f64(frame_ms / 1000.0), 1.0).unwrap();
            let mut send = f.start;
            for _ in 0..16 {
                let reply = f.slot(7, send);
                send = reply.max(send + pause);
            }
            let per = send.duration_since(f.start).as_secs_f64() / 16.0;
            assert!((per - per_ms / 1000.0).abs() < 1e-6, "{frame_ms} ms: {per}");
        }
    }
}

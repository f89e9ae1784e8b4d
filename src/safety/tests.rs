//! The filter on its own: untouched commands when nothing is near or nothing threatens, and
//! two filtered rovers on the simulator's drive model that never touch, head-on or crossing.
use proptest::prelude::*;

use super::*;
use crate::sim::contact::{overlap, TOUCH_MARGIN};
use crate::sim::PHYSICS_STEP_S;

const PERIOD_S: f64 = 0.1;

fn filter() -> Filter {
    Filter::new(
        SafetyConfig::default(),
        RoverParams::UNITY,
        Footprint::UNITY,
        PERIOD_S,
    )
}

fn body(x: f64, z: f64, heading_deg: f64, speed: f64) -> Body {
    Body {
        x,
        z,
        heading_deg,
        speed,
    }
}

proptest! {
    #![proptest_config(crate::proptest_cases::cases(32, "tests/fixtures/proptest/safety.txt"))]

    /// Beyond the radius nothing counts, whatever it does: the law's command, bit for bit.
    #[test]
    fn nothing_within_the_radius_leaves_the_command_alone(
        left in -100i32..=100, right in -100i32..=100,
        bearing in 0.0f64..360.0, beyond in 0.01f64..500.0,
        heading in 0.0f64..360.0, speed in -4.0f64..4.0,
        other_heading in 0.0f64..360.0, other_speed in -4.0f64..4.0,
        rock in 0.5f64..5.0,
    ) {
        let mut f = filter();
        let law = Command::power(left, right);
        let cfg = SafetyConfig::default();
        let (s, c) = bearing.to_radians().sin_cos();
        let d = cfg.radius + beyond;
        let other = body(d * s, d * c, other_heading, other_speed);
        let stone = Obstacle { x: -(d + rock) * s, z: -(d + rock) * c, radius: rock };
        let v = f.filter(&body(0.0, 0.0, heading, speed), law, &[other], &[stone]);
        prop_assert_eq!(v, Verdict { command: law, state: AvoidState::None, ttc_s: None });
    }
}

/// A leader ahead going its way, a follower behind at the convoy's spacing: within the
/// radius, and still the law's command untouched.
#[test]
fn a_convoy_at_its_spacing_is_left_alone() {
    let mut f = filter();
    let own = body(0.0, 0.0, 0.0, 2.5);
    let ahead = body(0.0, 13.5, 0.0, 2.5);
    let behind = body(0.0, -13.5, 0.0, 2.6);
    for law in [
        Command::power(60, 60),
        Command::power(100, 80),
        Command::power(-40, -40),
    ] {
        let v = f.filter(&own, law, &[ahead, behind], &[]);
        assert_eq!((v.command, v.state), (law, AvoidState::None));
        // The one behind is closing slowly: a time to collision, and a long one.
        assert!(v.ttc_s.is_some_and(|t| t > 60.0), "{v:?}");
    }
}

/// One filtered rover driven at full power straight at a standing rover or a rock: the
/// closest distance between circle edges (negative: overlap) and the states seen.
fn charge(standing: &[Body], rocks: &[Obstacle], speed: f64) -> (f64, Vec<AvoidState>) {
    let mut f = filter();
    let mut rover = DiffDrive::new(
        RoverParams::UNITY,
        RoverState {
            speed,
            ..RoverState::default()
        },
    );
    let law = Command::power(100, 100);
    let steps = (PERIOD_S / PHYSICS_STEP_S).round() as usize;
    let (mut closest, mut states) = (f64::INFINITY, Vec::new());
    for k in 0..200 {
        let t = k as f64 * PERIOD_S;
        let s = rover.state;
        let v = f.filter(
            &body(s.x, s.z, s.heading_deg, s.speed),
            law,
            standing,
            rocks,
        );
        states.push(v.state);
        rover.command(t, wheels(v.command));
        for j in 0..steps {
            rover.step(t + j as f64 * PHYSICS_STEP_S, PHYSICS_STEP_S);
            let s = rover.state;
            let (sin, cos) = s.heading_deg.to_radians().sin_cos();
            let (cx, cz) = f.centre(s.x, s.z, sin, cos);
            for o in standing {
                let d = (o.x - 0.2 * o.heading_deg.to_radians().sin() - cx)
                    .hypot(o.z - 0.2 * o.heading_deg.to_radians().cos() - cz);
                closest = closest.min(d - 2.0 * f.body_radius());
            }
            for r in rocks {
                closest = closest.min((r.x - cx).hypot(r.z - cz) - r.radius - f.body_radius());
            }
        }
    }
    (closest, states)
}

/// Full power at a rover standing across the path: the filter takes over in time and
/// keeps the separation (less what the prediction on 0.1 s steps can miss).
#[test]
fn full_power_at_a_standing_rover_is_refused() {
    let (closest, states) = charge(&[body(0.0, 30.0, 90.0, 0.0)], &[], 3.5);
    assert!(states.iter().any(|s| s.is_active()), "{states:?}");
    assert!(
        closest > 0.5 * SafetyConfig::default().min_separation,
        "{closest}"
    );
    // The very first tick, 30 units away, needs nothing yet.
    assert_eq!(states[0], AvoidState::None);
}

#[test]
fn a_rock_ahead_is_avoided_too() {
    let rock = Obstacle {
        x: 0.5,
        z: 30.0,
        radius: 3.0,
    };
    let (closest, states) = charge(&[], &[rock], 3.5);
    assert!(states.iter().any(|s| s.is_active()), "{states:?}");
    assert!(
        closest > 0.5 * SafetyConfig::default().min_separation,
        "{closest}"
    );
}

/// The time to collision of a rover closing on one standing across its path.
#[test]
fn ttc_is_that_of_the_circles() {
    let mut f = filter();
    let law = Command::power(100, 100);
    let v = f.filter(
        &body(0.0, 0.0, 0.0, 3.0),
        law,
        &[body(0.0, 30.0, 90.0, 0.0)],
        &[],
    );
    // Box centres 0.2 behind each GPS point; circles 2 x 1.48 apart; closing at 3.
    let gap = 0.2f64.hypot(30.2) - 2.0 * f.body_radius();
    let ttc = v.ttc_s.unwrap();
    assert!((ttc - gap / 3.0).abs() < 0.01, "{ttc} vs {}", gap / 3.0);
}

/// Time to reach: straight at a circle, past it, and inside it.
#[test]
fn time_to_reach_is_the_first_meeting() {
    assert_eq!(time_to_reach(0.0, 10.0, 0.0, -2.0, 4.0), Some(3.0));
    assert_eq!(time_to_reach(10.0, 10.0, 0.0, -2.0, 4.0), None);
    assert_eq!(time_to_reach(0.0, 10.0, 0.0, 2.0, 4.0), None);
    assert_eq!(time_to_reach(0.0, 1.0, 0.0, 2.0, 4.0), Some(0.0));
}

/// A law that only wants to get somewhere: full speed, steering at a goal.
fn goal_law(s: &RoverState, goal: (f64, f64)) -> Command {
    let want = (goal.0 - s.x).atan2(goal.1 - s.z).to_degrees();
    let err = (want - s.heading_deg + 540.0).rem_euclid(360.0) - 180.0;
    let diff = (8.0 * err).clamp(-120.0, 120.0);
    let common = 100.0 - diff.abs() / 2.0;
    Command::power(power(common + diff / 2.0), power(common - diff / 2.0))
}

/// Two rovers whose laws drive them through the same point, each with its own filter,
/// stepped as the World steps them (physics steps, dead time, a command per period). The
/// closest their boxes came (negative: the gap).
fn closest_boxes(
    a0: RoverState,
    b0: RoverState,
    plants: [RoverParams; 2],
    secs: f64,
    filtered: bool,
) -> f64 {
    let goal = |s: &RoverState| {
        let (sin, cos) = s.heading_deg.to_radians().sin_cos();
        (s.x + 200.0 * sin, s.z + 200.0 * cos)
    };
    let goals = [goal(&a0), goal(&b0)];
    let mut rovers = [DiffDrive::new(plants[0], a0), DiffDrive::new(plants[1], b0)];
    let mut filters = [filter(), filter()];
    let steps = (PERIOD_S / PHYSICS_STEP_S).round() as usize;
    let mut worst = f64::NEG_INFINITY;
    let ticks = (secs / PERIOD_S).round() as usize;
    for k in 0..ticks {
        let t = k as f64 * PERIOD_S;
        let seen = rovers.each_ref().map(|r| {
            let s = r.state;
            body(s.x, s.z, s.heading_deg, s.speed)
        });
        for i in 0..2 {
            let law = goal_law(&rovers[i].state, goals[i]);
            let sent = if filtered {
                let v = filters[i].filter(&seen[i], law, &[seen[1 - i]], &[]);
                v.command
            } else {
                law
            };
            rovers[i].command(t, wheels(sent));
        }
        for j in 0..steps {
            let now = t + j as f64 * PHYSICS_STEP_S;
            for r in rovers.iter_mut() {
                r.step(now, PHYSICS_STEP_S);
            }
            let fp = Footprint::UNITY;
            worst = worst.max(overlap(&rovers[0].state, &rovers[1].state, &fp));
        }
    }
    worst
}

/// Where two rovers start so that, each driving straight at its speed, they would meet
/// at the same point after `t_meet` s: `angle` between their headings (180: head-on),
/// `offset` sideways from an exact meeting.
fn meeting(angle: f64, t_meet: f64, va: f64, vb: f64, offset: f64) -> (RoverState, RoverState) {
    let a = RoverState {
        speed: va,
        ..RoverState::default()
    };
    let meet = (0.0, va * t_meet);
    let (s, c) = angle.to_radians().sin_cos();
    let b = RoverState {
        x: meet.0 - vb * t_meet * s + offset * c,
        z: meet.1 - vb * t_meet * c - offset * s,
        heading_deg: angle.rem_euclid(360.0),
        speed: vb,
        yaw_rate_dps: 0.0,
    };
    (a, b)
}

/// Without the filter these geometries collide: the property below is not empty.
#[test]
fn without_the_filter_they_would_collide() {
    let (a, b) = meeting(180.0, 6.0, 3.0, 3.0, 0.0);
    let without = closest_boxes(a, b, [RoverParams::UNITY; 2], 12.0, false);
    assert!(without > 0.0, "{without}");
    let with = closest_boxes(a, b, [RoverParams::UNITY; 2], 12.0, true);
    assert!(with < -TOUCH_MARGIN, "{with}");
}

proptest! {
    #![proptest_config(crate::proptest_cases::cases(16, "tests/fixtures/proptest/safety.txt"))]

    /// Head-on and crossing at any angle, at the convoy's speeds, each rover on a plant of
    /// its own (within the perturbed world's spreads) and each seeing the other from well
    /// inside the radius: their boxes never come within the touch margin.
    #[test]
    fn two_filtered_rovers_never_touch(
        angle in 90.0f64..270.0,
        t_meet in 5.0f64..10.0,
        va in 1.0f64..3.5,
        vb in 1.0f64..3.5,
        offset in -2.0f64..2.0,
        lag in 0.85f64..1.15,
        yaw in 0.85f64..1.15,
    ) {
        let (a, b) = meeting(angle, t_meet, va, vb, offset);
        let other = RoverParams {
            tau_up_s: RoverParams::UNITY.tau_up_s * lag,
            tau_down_s: RoverParams::UNITY.tau_down_s * lag,
            yaw_gain_dps: RoverParams::UNITY.yaw_gain_dps * yaw,
            ..RoverParams::UNITY
        };
        let worst = closest_boxes(a, b, [RoverParams::UNITY, other], 25.0, true);
        prop_assert!(worst < -TOUCH_MARGIN, "boxes came to {worst}");
    }
}

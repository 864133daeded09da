//! Every bound of a move's settings: just above it the setting is refused with its field and
//! rule, the bound itself is accepted and plans (a moving average longer than 10 s would
//! allocate its samples by the gigabyte; a huge one overflows the buffer size).

use xneck_shaper::reference::{
    MAX_ACCELERATION_DEG_S2, MAX_JERK_TIME_S, MAX_MOVE_TIME_S, MAX_TARGET_DEG, MAX_VELOCITY_DEG_S, Profile,
    ReferenceConfig, ReferenceTrack,
};
use xneck_shaper::tool_move::{MAX_ACCEL_M_S2, MAX_TARGET_M, MAX_VELOCITY_M_S, ToolMove, ToolMoveConfig};

/// The fastest control period (10 kHz).
const PERIOD_S: f64 = 1e-4;

fn above(bound: f64) -> f64 {
    bound * (1.0 + 1e-9)
}

#[test]
fn each_reference_bound_is_refused_just_above_it_and_accepted_at_it() {
    let jerk = ReferenceConfig::default;
    let quintic = || ReferenceConfig { profile: Profile::Quintic, ..ReferenceConfig::default() };
    let cases = [
        (
            ReferenceConfig { target_deg: above(MAX_TARGET_DEG), ..jerk() },
            ReferenceConfig { target_deg: MAX_TARGET_DEG, ..jerk() },
            "target_deg must be within -360..=360",
        ),
        (
            ReferenceConfig { target_deg: -above(MAX_TARGET_DEG), ..quintic() },
            ReferenceConfig { target_deg: -MAX_TARGET_DEG, ..quintic() },
            "target_deg must be within -360..=360",
        ),
        (
            ReferenceConfig { move_time_s: above(MAX_MOVE_TIME_S), ..quintic() },
            ReferenceConfig { move_time_s: MAX_MOVE_TIME_S, ..quintic() },
            "move_time_s must be within 0..=86400",
        ),
        (
            ReferenceConfig { max_velocity_deg_s: above(MAX_VELOCITY_DEG_S), ..jerk() },
            ReferenceConfig { max_velocity_deg_s: MAX_VELOCITY_DEG_S, ..jerk() },
            "max_velocity_deg_s must be within 0..=10000",
        ),
        (
            ReferenceConfig { max_acceleration_deg_s2: above(MAX_ACCELERATION_DEG_S2), ..jerk() },
            ReferenceConfig { max_acceleration_deg_s2: MAX_ACCELERATION_DEG_S2, ..jerk() },
            "max_acceleration_deg_s2 must be within 0..=1000000",
        ),
        (
            ReferenceConfig { jerk_time_s: above(MAX_JERK_TIME_S), ..jerk() },
            ReferenceConfig { jerk_time_s: MAX_JERK_TIME_S, ..jerk() },
            "jerk_time_s must be within 0..=10",
        ),
        (
            ReferenceConfig { jerk_time_s: 1e30, ..jerk() },
            ReferenceConfig { jerk_time_s: MAX_JERK_TIME_S, ..jerk() },
            "jerk_time_s must be within 0..=10",
        ),
    ];
    for (refused, accepted, expected) in cases {
        let e = ReferenceTrack::new(&refused, 0.0, PERIOD_S).unwrap_err().to_string();
        assert!(e.starts_with(expected), "expected {expected:?}, got {e:?}");
        assert_eq!(accepted.validate(), Ok(()), "{accepted:?}");
        let mut track = ReferenceTrack::new(&accepted, 0.0, PERIOD_S).unwrap();
        assert!(track.next_sample().unwrap().position == 0.0);
    }
}

#[test]
fn each_tool_move_bound_is_refused_just_above_it_and_accepted_at_it() {
    let d = ToolMoveConfig::default;
    let cases = [
        (
            ToolMoveConfig { target_m: [0.0, above(MAX_TARGET_M), 0.0], ..d() },
            ToolMoveConfig { target_m: [0.0, MAX_TARGET_M, 0.0], ..d() },
            "target_m must be within -100..=100",
        ),
        (
            ToolMoveConfig { target_m: [-above(MAX_TARGET_M), 0.0, 0.0], ..d() },
            ToolMoveConfig { target_m: [-MAX_TARGET_M; 3], ..d() },
            "target_m must be within -100..=100",
        ),
        (
            ToolMoveConfig { max_velocity_m_s: above(MAX_VELOCITY_M_S), ..d() },
            ToolMoveConfig { max_velocity_m_s: MAX_VELOCITY_M_S, ..d() },
            "max_velocity_m_s must be within 0..=100",
        ),
        (
            ToolMoveConfig { max_accel_m_s2: above(MAX_ACCEL_M_S2), ..d() },
            ToolMoveConfig { max_accel_m_s2: MAX_ACCEL_M_S2, ..d() },
            "max_accel_m_s2 must be within 0..=10000",
        ),
    ];
    for (refused, accepted, expected) in cases {
        let e = ToolMove::new(&refused, [0.0; 3], PERIOD_S).unwrap_err().to_string();
        assert!(e.starts_with(expected), "expected {expected:?}, got {e:?}");
        assert_eq!(accepted.validate(), Ok(()), "{accepted:?}");
        ToolMove::new(&accepted, [0.0; 3], PERIOD_S).unwrap().next_sample().unwrap();
    }
}

//! The prediction against runs of the simulator itself.

use super::*;

fn setup(params: Params, transfer_ms: f64) -> Setup {
    Setup {
        params,
        tuning: Tuning::paper(),
        controller: ControllerKind::FuzzyPid,
        engine: None,
        camera: CameraArgs { fps: 60.0, exposure_ms: 2.0, transfer_ms, readout_ms: 0.0, drop_rate: 0.0, seed: 0, record: false, encoder: true, encoder_step_m: pendulum_control::sensor::NXT_ENCODER_M_PER_COUNT, encoder_slip: None, encoder_link: pendulum_control::cart::EncoderLink::EachTick },
        observer: ObserverConfig::default(),
        dither: Default::default(),
        link: LinkModel { encoder: EncoderLink::EachTick, battery_v: None },
        motor: MotorModel::nxt_pair(),
        safety: SafetyConfig::default(),
    }
}

#[test]
fn the_link_and_the_battery_are_predicted() {
    let ideal = setup(Params::paper(), 28.0);
    // LEGO's Bluetooth turnaround, as the NXT driver measures it, at 7.4 V
    let bluetooth = Setup { link: LinkModel { encoder: EncoderLink::Polled { period_s: 0.031, delay_s: 0.031, t_std_s: 0.031 / 3f64.sqrt() }, battery_v: Some(7.4) }, ..setup(Params::paper(), 28.0) };
    let (a, b) = (predict(&ideal).unwrap(), predict(&bluetooth).unwrap());
    assert!(a.balanced && b.balanced, "{a:?} {b:?}");
    // the push lands on the cart, and the motors' back-EMF resists what
    // the loop did not predict: a geared cart is harder to push
    assert!(b.largest_impulse_n_s > a.largest_impulse_n_s, "{a:?} {b:?}");
    let line = b.line(&bluetooth);
    assert!(line.contains("the cart's link as measured (encoder every 31.0 ms, 31.0 ms late; motors at 7.40 V)"), "{line}");
    let unmeasured = Setup { link: LinkModel { encoder: EncoderLink::Unmeasured, battery_v: None }, ..setup(Params::paper(), 28.0) };
    assert!(a.line(&unmeasured).contains("(encoder timing not measured, taken as read at every tick; forces as commanded)"), "{}", a.line(&unmeasured));
}

#[test]
fn a_command_delay_the_observer_is_told_is_simulated() {
    // told of an 80 ms one-way link delay, the observer predicted for a
    // cart whose commands acted at once, and the simulator saw the rod
    // fall (`live` refused to start, though the loop balanced: 0.31°
    // over 20 s); the commands now act that late there too
    let mut delayed = Setup { observer: ObserverConfig { actuator_delay_s: 0.08, ..ObserverConfig::default() }, ..setup(Params::paper(), 29.0) };
    delayed.camera.drop_rate = 0.05;
    // as the NXT driver measured that link: Bluetooth's 30 ms turnaround and the 80 ms
    delayed.link = LinkModel { encoder: EncoderLink::Polled { period_s: 0.1105, delay_s: 0.1105, t_std_s: 0.1105 / 3f64.sqrt() }, battery_v: Some(9.0) };
    let p = predict(&delayed).unwrap();
    assert!(p.balanced, "{p:?}");
    assert!(p.line(&delayed).contains("; commands acting 80 ms late)"), "{}", p.line(&delayed));
}

#[test]
fn a_slower_camera_is_predicted_to_balance_worse() {
    let quick = predict(&setup(Params::paper(), 8.0)).unwrap();
    let slow = predict(&setup(Params::paper(), 150.0)).unwrap();
    assert!(quick.balanced && quick.theta_rms_deg < 1.0, "{quick:?}");
    assert!(slow.theta_rms_deg > quick.theta_rms_deg, "{slow:?} against {quick:?}");
    assert!(quick.largest_impulse_n_s >= 1.0 && quick.largest_impulse_n_s < BRACKET_N_S, "{quick:?}");
    let line = quick.line(&setup(Params::paper(), 8.0));
    assert!(line.contains("fuzzy-pid") && line.contains("9 ms latency") && line.contains("N·s"), "{line}");
}

#[test]
fn pushes_are_judged_by_lives_limits() {
    // live stops the motors at its own track limit (0.4 m by default), not
    // at the plant's track: pushed 6 s after a 3° release, the cart still
    // off centre, a loop that recovers 4 N·s within a metre does not
    // within 0.4 m, and less again within 0.2 m
    let metre = Setup { safety: SafetyConfig { track_limit_m: 1.0, ..SafetyConfig::default() }, ..setup(Params::paper(), 28.0) };
    let live = setup(Params::paper(), 28.0);
    let tight = Setup { safety: SafetyConfig { track_limit_m: 0.2, ..SafetyConfig::default() }, ..setup(Params::paper(), 28.0) };
    let (m, l, t) = (predict(&metre).unwrap(), predict(&live).unwrap(), predict(&tight).unwrap());
    assert!(m.balanced && l.balanced && t.balanced, "{m:?} {l:?} {t:?}");
    assert!(m.largest_impulse_n_s > l.largest_impulse_n_s && l.largest_impulse_n_s > t.largest_impulse_n_s, "{m:?} {l:?} {t:?}");
    let line = t.line(&tight);
    assert!(line.contains(&format!("impulses up to {:.2} N·s either way recovered 6 s after it, inside live's ±0.2 m and 30° limits", t.largest_impulse_n_s)), "{line}");
}

//! `calibrate plant` end to end (issue #22): recordings made with `live` on
//! the simulated rig through the NXT driver over a Bluetooth-timed link,
//! the plant identified from them, and the loop balancing the cart on the
//! gains designed for it.

mod common;

use std::path::Path;
use std::process::{Command, Stdio};

use common::{fails, mcap_messages, ok};

/// A heavier cart with a shorter rod (M +25 %, m ×2.4, l −38 %): the
/// simulated rig's true physics, which no recording or command is told.
const HEAVY: &str = "M = 1.0\nm = 0.1215\nl = 0.403\nI = 0.00151\nb = 0.7672\ng = 9.8\n";
/// The brick over Bluetooth timing (a reply 30 ms after each request), on a tired battery.
const CART: &str = "nxt:sim?link=bluetooth&battery=7.8";

fn rig() -> &'static str {
    concat!(env!("CARGO_MANIFEST_DIR"), "/tests/fixtures/rig_hanging.toml")
}

fn live(args: &[&str]) -> String {
    let out = Command::new(env!("CARGO_BIN_EXE_pendulum")).args(["live"]).args(args).stdin(Stdio::null()).output().unwrap();
    let err = String::from_utf8_lossy(&out.stderr).to_string();
    assert!(out.status.success() && err.contains("duration reached"), "live {args:?}: {err}");
    err
}

/// The real parts of `model --json`'s poles for a params file or rig, sorted.
fn poles(params: &Path) -> Vec<f64> {
    let v: serde_json::Value = serde_json::from_str(&ok(&["model", "--params", params.to_str().unwrap(), "--json"])).unwrap();
    let mut p: Vec<f64> = v["poles"].as_array().unwrap().iter().map(|z| z["re"].as_f64().unwrap()).collect();
    p.sort_by(f64::total_cmp);
    p
}

fn truth_rms_deg(mcap: &Path) -> (f64, f64) {
    let th: Vec<(f64, f64)> = mcap_messages(mcap)
        .iter()
        .filter(|m| m.0 == "/pendulum/truth")
        .filter_map(|m| {
            let v: serde_json::Value = serde_json::from_slice(&m.5).unwrap();
            // the physics' dense stream; the frames' own truths carry `frame`
            v["frame"].is_null().then(|| (v["t"].as_f64().unwrap(), v["theta"].as_f64().unwrap()))
        })
        .collect();
    let rms = (th.iter().map(|p| p.1.to_degrees().powi(2)).sum::<f64>() / th.len() as f64).sqrt();
    (rms, th.last().unwrap().0)
}

#[test]
fn calibrate_plant_identifies_a_heavier_cart_over_bluetooth_and_its_gains_balance_it() {
    let dir = tempfile::tempdir().unwrap();
    let heavy = dir.path().join("heavy.toml");
    std::fs::write(&heavy, HEAVY).unwrap();
    let (swing, excite, still) = (dir.path().join("swing.mcap"), dir.path().join("excite.mcap"), dir.path().join("still.mcap"));
    let p = |x: &Path| x.to_str().unwrap().to_string();
    // 1. the rod let go 17° off the bottom, the motors off
    let err = live(&["--camera", "sim", "--cart", CART, "--rig", rig(), "--sim-params", &p(&heavy), "--controller", "none", "--sim-theta0", "2.84", "--duration", "10", "--mcap", &p(&swing)]);
    assert!(err.contains("recorded with the motors off"), "{err}");
    // 2. the cart driven at two tones for 40 s, the rod hanging: b is what
    // the back-EMF's 57 N·s/m leaves of the damping, and 20 s put it 0–2 %
    // off (one run 3.3 % in CI with the old filter), 40 s within 1 %
    live(&["--camera", "sim", "--cart", CART, "--rig", rig(), "--sim-params", &p(&heavy), "--controller", "none", "--excite", "0.08@0.5+1.2", "--sim-theta0", "3.14159", "--duration", "40", "--mcap", &p(&excite)]);
    // 3. the plant, the cart's mass not given: M, l and b within 5 %. Its
    // slow pole hangs on b/(M+m), which a command's timing moves by 57 g a
    // millisecond through the back-EMF (one loaded run put it 3.9 % off)
    let fitted = dir.path().join("fitted.toml");
    let out = ok(&["calibrate", "plant", &p(&swing), &p(&excite), "--rod-mass", "0.1215", "-o", &p(&fitted)]);
    assert!(out.contains("poles") && out.contains("zeros") && out.contains("gains"), "{out}");
    // each recording's tracking is reported: the rig written keeps its camera and tags
    assert_eq!(out.matches("the rig tracks").count(), 2, "{out}");
    let plant_of = |f: &Path| -> toml::Table { toml::from_str::<toml::Table>(&std::fs::read_to_string(f).unwrap()).unwrap()["plant"].as_table().unwrap().clone() };
    let plant = plant_of(&fitted);
    let get = |t: &toml::Table, k: &str| t[k].as_float().unwrap();
    for (k, want) in [("M", 1.0), ("l", 0.403), ("b", 0.7672)] {
        assert!((get(&plant, k) / want - 1.0).abs() <= 0.05, "{k} = {} against {want}: {out}", get(&plant, k));
    }
    assert_eq!(get(&plant, "m"), 0.1215, "the rod's mass is the one given");
    // 3b. the cart weighed too: the delay is fitted, and l, b and every pole
    // come within the goals whatever the timing
    let cal = dir.path().join("cal.toml");
    let out = ok(&["calibrate", "plant", &p(&swing), &p(&excite), "--rod-mass", "0.1215", "--cart-mass", "1.0", "-o", &p(&cal)]);
    assert!(out.contains("fitted: the cart's mass given"), "{out}");
    let t: toml::Table = toml::from_str(&std::fs::read_to_string(&cal).unwrap()).unwrap();
    let plant = plant_of(&cal);
    for (k, want) in [("l", 0.403), ("b", 0.7672)] {
        assert!((get(&plant, k) / want - 1.0).abs() <= 0.05, "{k} = {} against {want}: {out}", get(&plant, k));
    }
    let (got, want) = (poles(&cal), poles(&heavy));
    assert_eq!(got.len(), want.len());
    for (g, w) in got.iter().zip(&want) {
        assert!((g / w - 1.0).abs() <= 0.03, "poles {got:?} against {want:?}: {out}");
    }
    // the gain is not fitted without the rod's centre of mass
    assert!(out.contains("actuator gain 1 (taken"), "{out}");
    assert_eq!(get(&plant, "motor_kt"), 0.317, "the drive's torque constant as the rig states it");
    let gains = t["gains"].as_table().expect("[gains] written beside [plant]");
    assert!(gains["kp"].as_float().unwrap() > 0.0 && gains["kd"].as_float().unwrap() > 0.0, "{gains:?}");
    // 4. the loop on what was identified, the cart being the heavy one
    let run = dir.path().join("run.mcap");
    live(&["--camera", "sim", "--cart", CART, "--params", &p(&cal), "--sim-params", &p(&heavy), "--controller", "fuzzy-pid", "--latency-ms", "30", "--sim-drop-rate", "0.05", "--sim-theta0", "0.0524", "--duration", "20", "--mcap", &p(&run)]);
    let (rms, end) = truth_rms_deg(&run);
    assert!(end > 19.5 && rms <= 0.5, "θ RMS {rms:.3}° over {end:.1} s");

    // 5. motors a fifth weaker than the rig's drive states (another motor,
    // other gearing): with the cart weighed and the rod's centre of mass
    // found, the fit finds the gain and the command's delay together (the
    // simulated brick's: 0) and writes the gain into the torque constant;
    // on the rig's own motors it finds 1
    let gain = |out: &str| -> f64 { out.split("actuator gain ").nth(1).and_then(|r| r.split(' ').next()).and_then(|v| v.parse().ok()).unwrap_or(f64::NAN) };
    // "actuator gain G ± S": within three of its standard errors of `want`,
    // which must be under 4 % (fitted with the delay, the gain's error
    // carries the delay's, about 3 %)
    let gain_near = |out: &str, want: f64| -> bool {
        let s: f64 = out.split("actuator gain ").nth(1).and_then(|r| r.split(' ').nth(2)).and_then(|v| v.parse().ok()).unwrap_or(f64::NAN);
        s < 0.04 * want && (gain(out) - want).abs() <= 3.0 * s
    };
    // "force delay D ± S ms (fitted with the gain…"
    let delay = |out: &str| -> (f64, f64) {
        let r = out.split("force delay ").nth(1).unwrap_or("");
        let mut w = r.split(' ');
        let d = w.next().and_then(|v| v.parse().ok()).unwrap_or(f64::NAN);
        (d, w.nth(1).and_then(|v| v.parse().ok()).unwrap_or(f64::NAN))
    };
    let weighed = ["--rod-mass", "0.1215", "--rod-com", "0.403", "--cart-mass", "1.0"];
    let given = [&weighed[..], &["--force-delay-ms", "0"]].concat();
    let out = ok(&[&["calibrate", "plant", &p(&swing), &p(&excite)][..], &weighed, &["-o", &p(&dir.path().join("own.toml"))]].concat());
    assert!(!out.contains("(taken") && gain_near(&out, 1.0), "{out}");
    let (d, d_std) = delay(&out);
    assert!(out.contains("(fitted with the gain") && d.abs() <= 3.0 * d_std && d_std > 0.0 && d_std < 1.5, "{out}");
    let weak = dir.path().join("weak.toml");
    std::fs::write(&weak, format!("{HEAVY}motor_kt = 0.26\n")).unwrap();
    let excite_weak = dir.path().join("excite-weak.mcap");
    live(&["--camera", "sim", "--cart", CART, "--rig", rig(), "--sim-params", &p(&weak), "--controller", "none", "--excite", "0.08@0.5+1.2", "--sim-theta0", "3.14159", "--duration", "40", "--mcap", &p(&excite_weak)]);
    let cal_weak = dir.path().join("cal-weak.toml");
    let out = ok(&[&["calibrate", "plant", &p(&swing), &p(&excite_weak)][..], &given, &["-o", &p(&cal_weak)]].concat());
    assert!(!out.contains("(taken") && (gain(&out) / (0.26 / 0.317) - 1.0).abs() <= 0.03, "{out}");
    let plant = plant_of(&cal_weak);
    assert!((get(&plant, "motor_kt") / 0.26 - 1.0).abs() <= 0.03, "{out}");
    assert!(out.contains("motor_kt 0.3170 → "), "{out}");
    for (k, want) in [("l", 0.403), ("b", 0.7672)] {
        assert!((get(&plant, k) / want - 1.0).abs() <= 0.05, "{k} = {} against {want}: {out}", get(&plant, k));
    }
    // the delay not given: fitted with the gain, which is then as good
    // within its error, the error wider by what the delay's costs it
    let out = ok(&[&["calibrate", "plant", &p(&swing), &p(&excite_weak)][..], &weighed, &["-o", &p(&cal_weak)]].concat());
    let (d, d_std) = delay(&out);
    assert!(gain_near(&out, 0.26 / 0.317) && d.abs() <= 3.0 * d_std, "{out}");
    // 6. a link that delays every telegram 15 ms on its way to the brick:
    // the counts come at 21 Hz, each sampled 15 ms after its stamp, and each
    // command acts 15 ms after it. The camera's cart x finds the counts'
    // lag; the weighed fit then finds the command's delay with the gain
    let delayed = dir.path().join("excite-delayed.mcap");
    live(&["--camera", "sim", "--cart", &format!("{CART}&delay_ms=15"), "--rig", rig(), "--sim-params", &p(&heavy), "--controller", "none", "--excite", "0.08@0.5+1.2", "--sim-theta0", "3.14159", "--duration", "20", "--mcap", &p(&delayed)]);
    let out = ok(&[&["calibrate", "plant", &p(&swing), &p(&delayed)][..], &weighed, &["-o", &p(&dir.path().join("delayed.toml"))]].concat());
    let line = out.lines().find(|l| l.contains("excite-delayed.mcap:")).unwrap_or("");
    let lag: f64 = line.split("sampled ").nth(1).and_then(|r| r.split(' ').next()).and_then(|v| v.parse().ok()).unwrap_or(f64::NAN);
    assert!((lag - 15.0).abs() <= 2.0 && line.contains("restamped"), "{out}");
    let (d, d_std) = delay(&out);
    assert!((d - 15.0).abs() <= 3.0 * d_std && d_std < 1.5 && gain_near(&out, 1.0), "{out}");
    assert!(out.contains("live --actuator-delay-ms 1"), "{out}");
    // "b = B ± S N·s/m"
    let b = out.split("b = ").nth(1).unwrap_or("").split(' ').collect::<Vec<_>>();
    let (b, b_std): (f64, f64) = (b[0].parse().unwrap_or(f64::NAN), b.get(2).and_then(|v| v.parse().ok()).unwrap_or(f64::NAN));
    assert!((b - 0.7672).abs() <= 3.0 * b_std && b_std < 0.1 * 0.7672, "{out}");
    // unweighed and the delay not given, it cannot be fitted, and the
    // refusal says what would let it
    let e = fails(&["calibrate", "plant", &p(&swing), &p(&delayed), "--rod-mass", "0.1215", "-o", &p(&dir.path().join("x.toml"))]);
    assert!(e.contains("counts lag 1") && e.contains("cart's mass") && e.contains("--force-delay-ms"), "{e}");

    // not weighed, the weaker motors hide in a heavier cart
    let unweighed = dir.path().join("unweighed.toml");
    let out = ok(&["calibrate", "plant", &p(&swing), &p(&excite_weak), "--rod-mass", "0.1215", "--rod-com", "0.403", "-o", &p(&unweighed)]);
    assert!(out.contains("actuator gain 1 (taken"), "{out}");
    assert!(get(&plant_of(&unweighed), "M") > 1.1, "{out}");

    // 7. the heavy cart with the dry friction of a LEGO drive train (1.4 N,
    // an NXT pair's no-load current): the loop told nothing runs it off
    // the track (docs/results.md); the fit, asked, finds the friction,
    // writes it, and the loop compensating it balances
    let dry = dir.path().join("dry.toml");
    std::fs::write(&dry, format!("{HEAVY}coulomb = 1.4\n")).unwrap();
    let excite_dry = dir.path().join("excite-dry.mcap");
    live(&["--camera", "sim", "--cart", CART, "--rig", rig(), "--sim-params", &p(&dry), "--controller", "none", "--excite", "0.08@0.5+1.2", "--sim-theta0", "3.14159", "--duration", "40", "--mcap", &p(&excite_dry)]);
    let e = fails(&["calibrate", "plant", &p(&swing), &p(&excite_dry), "--rod-mass", "0.1215", "-o", &p(&dir.path().join("x.toml"))]);
    assert!(e.contains("dry friction") && e.contains("--dry-friction"), "{e}");
    let cal_dry = dir.path().join("cal-dry.toml");
    let out = ok(&["calibrate", "plant", &p(&swing), &p(&excite_dry), "--rod-mass", "0.1215", "--dry-friction", "-o", &p(&cal_dry)]);
    let plant = plant_of(&cal_dry);
    assert!((get(&plant, "coulomb") / 1.4 - 1.0).abs() <= 0.05 && (get(&plant, "M") - 1.0).abs() <= 0.05, "{out}");
    let run_dry = dir.path().join("run-dry.mcap");
    let err = live(&["--camera", "sim", "--cart", CART, "--params", &p(&cal_dry), "--sim-params", &p(&dry), "--controller", "fuzzy-pid", "--latency-ms", "30", "--sim-drop-rate", "0.05", "--sim-theta0", "0.0524", "--duration", "20", "--mcap", &p(&run_dry)]);
    assert!(err.contains("N of dry friction (`coulomb`) is compensated in each command"), "live says it compensates: {err}");
    let (rms, end) = truth_rms_deg(&run_dry);
    assert!(end > 19.5 && rms <= 0.5, "θ RMS {rms:.3}° over {end:.1} s with the dry friction compensated");

    // 8. and with the static friction of a LEGO drive train (2.1 N to start
    // the cart, 1.4 N to keep it sliding), which no servo's recording
    // shows: `--excite ramp` pushes from rest until the cart breaks away,
    // and `--breakaway` finds the stiction from those ramps (told only the
    // sliding friction, a cart with twice it ran off the track:
    // docs/results.md)
    let sticky = dir.path().join("sticky.toml");
    std::fs::write(&sticky, format!("{HEAVY}coulomb = 1.4\nstiction = 2.1\n")).unwrap();
    let (excite_sticky, ramps) = (dir.path().join("excite-sticky.mcap"), dir.path().join("ramps.mcap"));
    live(&["--camera", "sim", "--cart", CART, "--rig", rig(), "--sim-params", &p(&sticky), "--controller", "none", "--excite", "0.08@0.5+1.2", "--sim-theta0", "3.14159", "--duration", "40", "--mcap", &p(&excite_sticky)]);
    let err = live(&["--camera", "sim", "--cart", CART, "--rig", rig(), "--params", &p(&dry), "--sim-params", &p(&sticky), "--controller", "none", "--excite", "ramp", "--sim-theta0", "3.14159", "--duration", "30", "--mcap", &p(&ramps)]);
    assert!(!err.contains("is compensated"), "a ramp measures the dry friction, and compensates none: {err}");
    // each ramp's force rises from rest, sent as at standstill
    let commands: Vec<serde_json::Value> = mcap_messages(&ramps).iter().filter(|m| m.0 == "/cart/command").map(|m| serde_json::from_slice(&m.5).unwrap()).collect();
    let pushing: Vec<&serde_json::Value> = commands.iter().filter(|c| c["force"].as_f64().is_some_and(|f| f != 0.0)).collect();
    assert!(pushing.len() > 100 && pushing.iter().all(|c| c["hold_velocity"].as_f64() == Some(0.0)), "{:?}", &pushing[..pushing.len().min(3)]);
    let cal_sticky = dir.path().join("cal-sticky.toml");
    let out = ok(&["calibrate", "plant", &p(&swing), &p(&excite_sticky), "--rod-mass", "0.1215", "--dry-friction", "--breakaway", &p(&ramps), "-o", &p(&cal_sticky)]);
    let plant = plant_of(&cal_sticky);
    let static_line = out.lines().find(|l| l.starts_with("static  stiction = ")).unwrap_or_default();
    assert!((get(&plant, "stiction") / 2.1 - 1.0).abs() <= 0.05 && (get(&plant, "coulomb") / 1.4 - 1.0).abs() <= 0.05, "{out}");
    assert!(static_line.contains("break-aways, +X") && static_line.contains("−X") && static_line.contains("0 ramps never moved"), "{out}");
    let run_sticky = dir.path().join("run-sticky.mcap");
    let err = live(&["--camera", "sim", "--cart", CART, "--params", &p(&cal_sticky), "--sim-params", &p(&sticky), "--controller", "fuzzy-pid", "--latency-ms", "30", "--sim-drop-rate", "0.05", "--sim-theta0", "0.0524", "--duration", "20", "--mcap", &p(&run_sticky)]);
    assert!(err.contains("rising to the static 2."), "live says it compensates the static friction: {err}");
    let (rms, end) = truth_rms_deg(&run_sticky);
    assert!(end > 19.5 && rms <= 0.5, "θ RMS {rms:.3}° over {end:.1} s with the static friction measured and compensated");
    // ramps it cannot use, and a plant without the sliding friction to start from
    let e = fails(&["calibrate", "plant", &p(&swing), &p(&excite_sticky), "--rod-mass", "0.1215", "--dry-friction", "--breakaway", &p(&excite_sticky), "-o", &p(&dir.path().join("x.toml"))]);
    assert!(e.contains("ramps from rest broke away") && e.contains("--excite ramp"), "{e}");
    let e = fails(&["calibrate", "plant", &p(&swing), &p(&excite), "--rod-mass", "0.1215", "--breakaway", &p(&ramps), "-o", &p(&dir.path().join("x.toml"))]);
    assert!(e.contains("--dry-friction"), "{e}");
    for bad in ["ramp@0", "ramp@9", "ramp@x", "rampy"] {
        let e = fails(&["live", "--camera", "sim", "--cart", "sim", "--controller", "none", "--excite", bad, "--duration", "1"]);
        assert!(e.contains("bad --excite") && e.contains("ramp[@N_PER_S]"), "{bad}: {e}");
    }

    // recordings it cannot use: each refused in one line, naming what to redo
    let e = fails(&["calibrate", "plant", &p(&swing), "--rod-mass", "0.1215", "-o", &p(&dir.path().join("x.toml"))]);
    assert!(e.contains("no recording has forces") && e.contains("--excite"), "{e}");
    for bad in ["0", "nan", "-0.1"] {
        let e = fails(&["calibrate", "plant", &p(&swing), &p(&excite), "--rod-mass", bad, "-o", &p(&dir.path().join("x.toml"))]);
        assert!(e.contains("--rod-mass"), "{e}");
    }
    // a cart that hardly moves
    live(&["--camera", "sim", "--cart", CART, "--rig", rig(), "--sim-params", &p(&heavy), "--controller", "none", "--excite", "0.002@0.5", "--sim-theta0", "3.14159", "--duration", "6", "--mcap", &p(&still)]);
    let e = fails(&["calibrate", "plant", &p(&swing), &p(&still), "--rod-mass", "0.1215", "-o", &p(&dir.path().join("x.toml"))]);
    assert!(e.contains("hardly moves") && e.contains("--excite"), "{e}");
    // a rod that hardly swings: the still cart's recording alone, twice
    let e = fails(&["calibrate", "plant", &p(&still), "--rod-mass", "0.1215", "-o", &p(&dir.path().join("x.toml"))]);
    assert!(e.contains("hardly swings"), "{e}");
    // a rod mass the recordings cannot hold: its centre beyond the equivalent length
    let e = fails(&["calibrate", "plant", &p(&swing), &p(&excite), "--rod-mass", "0.02", "-o", &p(&dir.path().join("x.toml"))]);
    assert!(e.contains("disagree") && e.contains("rod's mass"), "{e}");
    assert!(!dir.path().join("x.toml").exists(), "no output from a refused calibration");
}

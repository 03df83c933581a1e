//! A long `sim --sensor vision --mcap` streams its recording as it runs:
//! its memory does not grow with the run's length (issue #23). Alone in
//! its test binary, so that the children's peak memory is this test's own.

use std::path::Path;
use std::process::Command;

/// The largest peak resident set of any child waited for so far, bytes.
fn children_peak_rss() -> u64 {
    let mut usage: libc::rusage = unsafe { std::mem::zeroed() };
    // SAFETY: getrusage fills the struct it is given
    let rc = unsafe { libc::getrusage(libc::RUSAGE_CHILDREN, &mut usage) };
    assert_eq!(rc, 0, "getrusage");
    usage.ru_maxrss as u64 * 1024
}

fn sim(duration_s: u32, mcap: &Path) {
    let out = Command::new(env!("CARGO_BIN_EXE_pendulum"))
        .args(["sim", "--sensor", "vision", "--duration", &duration_s.to_string(), "--mcap"])
        .arg(mcap)
        .output()
        .expect("pendulum runs");
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
}

/// Messages per topic, read back by the mcap crate.
fn topics(path: &Path) -> std::collections::BTreeMap<String, usize> {
    let bytes = std::fs::read(path).unwrap();
    let mut n = std::collections::BTreeMap::new();
    let mut last = 0;
    for m in mcap::MessageStream::new(&bytes).unwrap() {
        let m = m.unwrap();
        *n.entry(m.channel.topic.clone()).or_insert(0) += 1;
        // written in time order, though frames and tests come in late
        assert!(m.log_time + 2_000_000_000 >= last, "{} at {} ns after {} ns", m.channel.topic, m.log_time, last);
        last = last.max(m.log_time);
    }
    n
}

#[test]
fn a_long_recorded_run_keeps_its_memory() {
    let dir = tempfile::tempdir().unwrap();
    let (short, long) = (dir.path().join("short.mcap"), dir.path().join("long.mcap"));
    sim(20, &short);
    let after_short = children_peak_rss();
    sim(80, &long);
    let after_long = children_peak_rss();
    // 60 s more of 60 fps frames held as JPEG until the end took 56 MB
    // (121 MB at 20 s, 177 MB at 80 s, before the recording was streamed)
    let grew = after_long.saturating_sub(after_short);
    eprintln!("peak RSS {} MB after 20 s, {} MB after 80 s", after_short >> 20, after_long >> 20);
    assert!(grew < 20 << 20, "80 s took {} MB more than 20 s", grew >> 20);
    // and the recording has every frame and every tick
    let (s, l) = (topics(&short), topics(&long));
    for topic in ["/camera/image", "/pendulum/estimate", "/pendulum/state", "/pendulum/truth", "/cart/command"] {
        let (a, b) = (s.get(topic).copied().unwrap_or(0), l.get(topic).copied().unwrap_or(0));
        assert!(a > 0 && b > 3 * a, "{topic}: {a} messages in 20 s, {b} in 80 s");
    }
    assert_eq!(l["/pendulum/truth"], 8000, "one truth per 100 Hz tick");
}

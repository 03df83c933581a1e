//! `pendulum`: a camera as the angle sensor of an inverted pendulum on a cart,
//! balanced by fuzzy and PID controllers. See README.md and docs/reference.md for every verb.

mod camera;
mod carts;
mod cli;
mod cmd;
mod io;
mod plot;
mod print;
mod progress;
mod report;
mod rows;

use clap::Parser;

fn main() {
    // FFmpeg and OpenCV print their own multi-line complaints about bad
    // input; our errors already say what failed, in one line. A user who
    // wants them can set these variables.
    for (k, v) in [("OPENCV_FFMPEG_LOGLEVEL", "-8"), ("OPENCV_LOG_LEVEL", "SILENT")] {
        if std::env::var_os(k).is_none() {
            std::env::set_var(k, v);
        }
    }
    // OpenCV reads OPENCV_LOG_LEVEL when the library loads, before main:
    // set the level directly too
    if std::env::var_os("OPENCV_LOG_LEVEL").is_none_or(|v| v == "SILENT") {
        let _ = opencv::core::set_log_level(opencv::core::LogLevel::LOG_LEVEL_SILENT);
    }
    let cli = match cli::Cli::try_parse() {
        Ok(c) => c,
        Err(e) => {
            use clap::error::ErrorKind;
            if matches!(e.kind(), ErrorKind::DisplayHelp | ErrorKind::DisplayVersion | ErrorKind::DisplayHelpOnMissingArgumentOrSubcommand) {
                let _ = e.print();
                std::process::exit(if e.kind() == ErrorKind::DisplayHelpOnMissingArgumentOrSubcommand { 2 } else { 0 });
            }
            eprintln!("{} (see --help)", clap_one_line(&e.render().to_string()));
            std::process::exit(2);
        }
    };
    init_logging(cli.verbose);
    // `live` stops its motors on a signal itself; every other verb removes
    // its unfinished temporaries and exits
    if !matches!(cli.command, cli::Command::Live(_)) {
        let _ = ctrlc::set_handler(|| {
            let n = pendulum_outputs::remove_temporaries();
            eprintln!("interrupted: {n} unfinished output{} removed", if n == 1 { "" } else { "s" });
            std::process::exit(130);
        });
    }
    // a reader that stops reading (`pendulum eval … | head`) ends the run
    // quietly, as it ends `cat`: print! panics on the closed pipe, and
    // unwinding (not a default SIGPIPE death) still removes unfinished
    // outputs and, in `live`, brakes the motors
    let hook = std::panic::take_hook();
    std::panic::set_hook(Box::new(move |info| {
        if !is_broken_pipe(info.payload()) {
            hook(info);
        }
    }));
    match std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| cmd::run(cli))) {
        Ok(Ok(())) => {}
        Ok(Err(e)) if e.chain().any(|c| c.downcast_ref::<std::io::Error>().is_some_and(|io| io.kind() == std::io::ErrorKind::BrokenPipe)) => {}
        Ok(Err(e)) => {
            eprintln!("error: {}", one_line_error(&format!("{e:#}")));
            std::process::exit(1);
        }
        Err(p) if is_broken_pipe(&*p) => {}
        Err(p) => std::panic::resume_unwind(p),
    }
}

/// The panic `print!` raises when standard output's reader has gone.
fn is_broken_pipe(payload: &(dyn std::any::Any + Send)) -> bool {
    let text = payload.downcast_ref::<String>().map(String::as_str).or_else(|| payload.downcast_ref::<&str>().copied()).unwrap_or("");
    text.starts_with("failed printing to stdout") && text.contains("Broken pipe")
}

/// Longest error line printed, in characters: a message quoting a huge
/// input is cut here (the quoting code keeps its own quotes short too).
const MAX_ERROR_CHARS: usize = 1000;

/// An error chain as one line: OpenCV's multi-line reports lose their
/// source-file prefix (`OpenCV(4.6.0) ./modules/…cpp:674: error: `) and
/// their `(code: …)` trailer, keeping the reason; any line breaks become
/// spaces; a very long message is cut.
fn one_line_error(text: &str) -> String {
    let mut s = io::one_line(text);
    while let Some(i) = s.find("OpenCV(") {
        let Some(j) = s[i..].find(": error: ") else { break };
        s.replace_range(i..i + j + ": error: ".len(), "");
    }
    while let Some(i) = s.find(" (code: ") {
        let Some(j) = s[i..].find(')') else { break };
        s.replace_range(i..i + j + 1, "");
    }
    match s.char_indices().nth(MAX_ERROR_CHARS) {
        Some((end, _)) => format!("{}… (message cut at {MAX_ERROR_CHARS} characters)", &s[..end]),
        None => s,
    }
}

/// Clap's message in one line: its first line names the problem, and the
/// indented lines under it (until the usage) name the arguments concerned,
/// e.g. which required ones are missing.
fn clap_one_line(text: &str) -> String {
    let mut lines = text.lines();
    let mut out = lines.next().unwrap_or("invalid arguments").trim_end().trim_end_matches(':').to_string();
    // clap's "For more information, try '--help'." is said as "(see --help)"
    let rest: Vec<&str> = lines.take_while(|l| !l.trim_start().starts_with("Usage:")).map(str::trim).filter(|l| !l.is_empty() && !l.starts_with("For more information")).collect();
    let (tips, listed): (Vec<&str>, Vec<&str>) = rest.into_iter().partition(|l| l.starts_with("tip:"));
    if !listed.is_empty() {
        out = format!("{out}: {}", listed.join(", "));
    }
    for t in tips {
        out = format!("{out} ({t})");
    }
    out
}

fn init_logging(verbose: u8) {
    let default = match verbose {
        0 => "warn",
        1 => "info",
        _ => "debug",
    };
    let filter = tracing_subscriber::EnvFilter::try_from_default_env().unwrap_or_else(|_| tracing_subscriber::EnvFilter::new(default));
    // colours only for a terminal: a log redirected to a file stays plain text
    let ansi = std::io::IsTerminal::is_terminal(&std::io::stderr());
    tracing_subscriber::fmt().with_env_filter(filter).with_writer(std::io::stderr).with_ansi(ansi).with_target(false).init();
}

#[cfg(test)]
mod tests {
    #[test]
    fn opencv_reports_become_one_line_with_their_reason() {
        let e = "cam.yaml: not a YAML calibration: OpenCV(4.6.0) ./modules/core/src/persistence_yml.cpp:674: error: (-212:Parsing error) parseValue in function '(9): Missing , between the elements'\n (code: StsParseError, -212)";
        assert_eq!(super::one_line_error(e), "cam.yaml: not a YAML calibration: (-212:Parsing error) parseValue in function '(9): Missing , between the elements'");
        let long = "x".repeat(5000);
        assert!(super::one_line_error(&long).chars().count() < 1100);
    }
}

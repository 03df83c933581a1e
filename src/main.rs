//! `pendulum`: a camera as the angle sensor of an inverted pendulum on a cart,
//! balanced by fuzzy and PID controllers. See README.md for every verb.

mod carts;
mod cli;
mod cmd;
mod io;
mod plot;
mod view;
mod progress;

use clap::Parser;

fn main() {
    // FFmpeg and OpenCV print their own multi-line complaints about bad
    // input; our errors already say what failed, in one line. A user who
    // wants them can set these variables.
    for (k, v) in [("OPENCV_FFMPEG_LOGLEVEL", "-8"), ("OPENCV_LOG_LEVEL", "ERROR")] {
        if std::env::var_os(k).is_none() {
            std::env::set_var(k, v);
        }
    }
    // OpenCV reads OPENCV_LOG_LEVEL when the library loads, before main:
    // set the level directly too
    if std::env::var_os("OPENCV_LOG_LEVEL").is_none_or(|v| v == "ERROR") {
        let _ = opencv::core::set_log_level(opencv::core::LogLevel::LOG_LEVEL_ERROR);
    }
    let cli = match cli::Cli::try_parse() {
        Ok(c) => c,
        Err(e) => {
            use clap::error::ErrorKind;
            if matches!(e.kind(), ErrorKind::DisplayHelp | ErrorKind::DisplayVersion | ErrorKind::DisplayHelpOnMissingArgumentOrSubcommand) {
                let _ = e.print();
                std::process::exit(if e.kind() == ErrorKind::DisplayHelpOnMissingArgumentOrSubcommand { 2 } else { 0 });
            }
            // one line: clap's first line names the problem
            let text = e.render().to_string();
            let first = text.lines().next().unwrap_or("invalid arguments");
            eprintln!("{first} (see --help)");
            std::process::exit(2);
        }
    };
    init_logging(cli.verbose);
    if let Err(e) = cmd::run(cli) {
        eprintln!("error: {e:#}");
        std::process::exit(1);
    }
}

fn init_logging(verbose: u8) {
    let default = match verbose {
        0 => "warn",
        1 => "info",
        _ => "debug",
    };
    let filter = tracing_subscriber::EnvFilter::try_from_default_env().unwrap_or_else(|_| tracing_subscriber::EnvFilter::new(default));
    tracing_subscriber::fmt().with_env_filter(filter).with_writer(std::io::stderr).with_target(false).init();
}

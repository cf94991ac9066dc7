//! `egtqc-launch FILE [name:=value ...]`: the same as `egtqc launch`, without the learner.

use clap::Parser;

#[derive(Parser)]
#[command(
    name = "egtqc-launch",
    version,
    about = "Run a ROS 2 launch YAML file without ROS"
)]
struct Cli {
    #[command(flatten)]
    launch: egtqc_launch::cli::LaunchArgs,
}

fn main() {
    use tracing_subscriber::layer::SubscriberExt;
    use tracing_subscriber::util::SubscriberInitExt;
    tracing_subscriber::fmt()
        .with_writer(std::io::stderr)
        .with_ansi(egtqc_launch::logging::colour(
            std::io::IsTerminal::is_terminal(&std::io::stderr()),
        ))
        .finish()
        .with(egtqc_launch::logging::filter_from_env("info"))
        .init();
    let cli = Cli::parse();
    match egtqc_launch::cli::run(&cli.launch) {
        Ok(code) => std::process::exit(code),
        Err(e) => {
            eprintln!("error: {e:#}");
            std::process::exit(1);
        }
    }
}

use clap::Parser;
use irland::cli::{Cli, Command};

fn main() -> std::process::ExitCode {
    tracing_subscriber::fmt()
        .with_env_filter(tracing_subscriber::EnvFilter::try_from_default_env().unwrap_or_else(|_| "warn".into()))
        .with_writer(std::io::stderr)
        .init();
    // A panicking task must end the process (non-zero) so that systemd restarts it.
    let default_hook = std::panic::take_hook();
    std::panic::set_hook(Box::new(move |info| {
        default_hook(info);
        std::process::exit(101);
    }));
    let cli = Cli::parse();
    let result = match &cli.command {
        Command::Run(a) => irland::cli::run::run(a),
        Command::CheckConfig(a) => irland::cli::run::check_config(a),
        Command::Sim(a) => irland::cli::sim::run(a),
        Command::Estimate(a) => irland::cli::estimate::run(a),
        Command::Plot(a) => irland::cli::plot::run(a),
        Command::Hil(a) => irland::cli::hil::run(a),
        Command::Gcs(a) => irland::cli::gcs::gcs(a),
        Command::CheckAxes(a) => irland::cli::check_axes::check_axes(a),
        // Their exit codes say more than success or failure.
        Command::Replay(a) => return irland::cli::replay::run(a),
        Command::Doctor(a) => return irland::cli::doctor::doctor(a),
    };
    match result {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e:#}");
            std::process::ExitCode::FAILURE
        }
    }
}

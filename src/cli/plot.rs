//! `irland plot`: the paper's Fig. 10 from a flight log.

use std::path::PathBuf;

#[derive(Debug, clap::Args)]
pub struct PlotArgs {
    /// `flight.csv` from a run folder, or a log from `irland sim --log-dir`.
    #[arg(long)]
    pub log: PathBuf,
    /// `.svg` or `.png`.
    #[arg(long)]
    pub output: PathBuf,
}

pub fn run(args: &PlotArgs) -> anyhow::Result<()> {
    crate::record::plot::plot(&args.log, &args.output)?;
    println!("wrote {}", args.output.display());
    Ok(())
}

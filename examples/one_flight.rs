//! One simulated flight with its transitions, deck contacts and a trace every 0.2 s:
//! `cargo run --release --example one_flight -- rotate-cw 7` (scenario, seed).

use irland::config::Config;
use irland::sim::flight::{run_flight, FlightOptions};
use irland::sim::scenario::Scenario;

fn main() -> anyhow::Result<()> {
    let mut args = std::env::args().skip(1);
    let scenario = Scenario::load(&args.next().unwrap_or_else(|| "circle-cw".into()))?;
    let seed: u64 = args.next().map(|s| s.parse()).transpose()?.unwrap_or(1);
    let r = run_flight(&scenario, &Config::default(), seed, FlightOptions { record: true, ..Default::default() });
    println!("success {} failure {:?}, {:.1} s simulated", r.success, r.failure, r.sim_time_s);
    for t in &r.transitions {
        println!("{:7.3} s  {} → {}: {}", t.at_s, t.from, t.to, t.reason);
    }
    for c in &r.contacts {
        println!(
            "contact {:.3} s: deck {} offset ({:+.1}, {:+.1}) cm, {:.2} m/s down",
            c.t_s,
            c.on_deck,
            c.offset_m.x * 100.0,
            c.offset_m.y * 100.0,
            c.vertical_speed_mps
        );
    }
    for row in r.log.iter().step_by(50) {
        println!(
            "{:6.2} {:10} true ({:+.3}, {:+.3}, {:+.3})  set ({:+.3}, {:+.3}, {:+.3})  thrust {}",
            row.t_s,
            row.state,
            row.true_x_m,
            row.true_y_m,
            row.true_z_m,
            row.set_x_m,
            row.set_y_m,
            row.set_z_m,
            row.thrust
        );
    }
    Ok(())
}

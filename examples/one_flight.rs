use irland::sim::flight::{run_flight, FlightOptions};
use irland::sim::scenario::Scenario;
use irland::stack::StackConfig;

fn main() {
    let name = std::env::args().nth(1).unwrap_or("circle-cw".into());
    let seed: u64 = std::env::args().nth(2).map(|s| s.parse().unwrap()).unwrap_or(1);
    let s = Scenario::load(&name).unwrap();
    let t = std::time::Instant::now();
    let r = run_flight(&s, &StackConfig::default(), seed, FlightOptions { record: true, ..Default::default() });
    println!(
        "wall {:?} sim {:.1}s success {} failure {:?} touchdown {:?}",
        t.elapsed(),
        r.sim_time_s,
        r.success,
        r.failure,
        r.touchdown
    );
    for c in &r.contacts {
        println!("contact {c:?}");
    }
    for tr in &r.transitions {
        println!("{:7.3} {} -> {}: {}", tr.0, tr.1, tr.2, tr.3);
    }
    for (i, row) in r.log.iter().enumerate() {
        if row.state == "tracking" && i % 25 == 0 {
            println!("{:6.2} {:10} true ({:+.3},{:+.3},{:+.3}) yaw {:+.2} est ({:+.3},{:+.3},{:+.3}) set ({:+.3},{:+.3},{:+.3}) thr {} pan {:+.2} tilt {:+.2}",
                row.t_s, row.state, row.true_x_m, row.true_y_m, row.true_z_m, row.true_yaw_rad, row.est_x_m, row.est_y_m, row.est_z_m, row.set_x_m, row.set_y_m, row.set_z_m, row.thrust, row.pan_rad, row.tilt_rad);
        }
    }
}

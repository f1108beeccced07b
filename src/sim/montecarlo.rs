//! Monte-Carlo flights in simulated time, in parallel over the cores, with the paper's
//! table layout and a machine-readable summary.

use std::sync::atomic::{AtomicUsize, Ordering};

use rayon::prelude::*;
use serde::Serialize;

use super::flight::{run_flight, FlightOptions, FlightResult};
use super::metrics::{ErrorAcc, PhaseAccs, PhaseStats, PhaseTilts, TiltStats, PHASES};
use super::scenario::Scenario;
use crate::config::Config;
use crate::estimate::Method;

/// Seed of flight `i` of a run seeded with `seed` (SplitMix64, so neighbours differ).
pub fn flight_seed(seed: u64, i: usize) -> u64 {
    let mut z = seed.wrapping_add((i as u64 + 1).wrapping_mul(0x9E37_79B9_7F4A_7C15));
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

#[derive(Debug, Clone, Serialize)]
pub struct TouchdownStats {
    pub samples: u64,
    pub mean: XyCm,
    pub std: XyCm,
    pub max_abs: XyCm,
    pub max_radial_cm: f64,
    pub mean_vertical_speed_mps: f64,
}

#[derive(Debug, Clone, Copy, Serialize)]
pub struct XyCm {
    pub x_cm: f64,
    pub y_cm: f64,
}

/// The no-drop rule as the world judged it (`FlightResult::safety`), in flights.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize)]
pub struct NoDropAudit {
    /// Flights whose motors stopped with the skids clear of every surface.
    pub motor_stops_in_air: usize,
    /// Flights with a serial thrust below half of hover in the air.
    pub thrust_cuts_in_air: usize,
    /// Flights that ended with the motors running on the deck, unannounced.
    pub motors_left_running_on_deck: usize,
}

impl NoDropAudit {
    fn add(&mut self, a: &super::flight::SafetyAudit) {
        self.motor_stops_in_air += usize::from(a.motor_stops_in_air > 0);
        self.thrust_cuts_in_air += usize::from(a.thrust_cut_steps_in_air > 0);
        self.motors_left_running_on_deck += usize::from(a.motors_left_running_on_deck);
    }
}

#[derive(Debug, Clone, Serialize)]
pub struct FailureRecord {
    pub flight: usize,
    pub seed: u64,
    pub phase: String,
    pub reason: String,
}

/// The summary `irland sim --json` writes.
#[derive(Debug, Clone, Serialize)]
pub struct Summary {
    pub scenario: String,
    pub estimator: Method,
    pub feed_forward: bool,
    pub flights: usize,
    pub succeeded: usize,
    pub success_rate: f64,
    pub sim_time_s: f64,
    pub wall_time_s: f64,
    pub phases: std::collections::BTreeMap<String, PhaseStats>,
    /// Estimate − desired: the error as the paper's tables measure it (the UAV's own view,
    /// estimation noise included).
    pub phases_as_estimated: std::collections::BTreeMap<String, PhaseStats>,
    pub estimation: std::collections::BTreeMap<String, PhaseStats>,
    /// The stack's commanded pitch and roll per phase, degrees: the effort behind the
    /// errors above.
    pub commanded_tilt: std::collections::BTreeMap<String, TiltStats>,
    pub touchdown: TouchdownStats,
    /// Whether anything dropped the vehicle (motors stopped or thrust cut in the air).
    pub no_drop: NoDropAudit,
    pub failures: Vec<FailureRecord>,
}

fn by_phase(accs: &PhaseAccs) -> std::collections::BTreeMap<String, PhaseStats> {
    PHASES.iter().enumerate().map(|(i, p)| (p.to_string(), accs.0[i].stats())).collect()
}

/// Runs `flights` flights; `progress` is called after each with (done, succeeded).
pub fn run(
    scenario: &Scenario,
    cfg: &Config,
    flights: usize,
    seed: u64,
    progress: &(dyn Fn(usize, usize) + Sync),
) -> (Summary, Vec<FlightResult>) {
    let start = std::time::Instant::now();
    let done = AtomicUsize::new(0);
    let ok = AtomicUsize::new(0);
    let results: Vec<FlightResult> = (0..flights)
        .into_par_iter()
        .map(|i| {
            let r = run_flight(scenario, cfg, flight_seed(seed, i), FlightOptions::default());
            let d = done.fetch_add(1, Ordering::Relaxed) + 1;
            let s = ok.fetch_add(r.success as usize, Ordering::Relaxed) + r.success as usize;
            progress(d, s);
            r
        })
        .collect();
    (summarise(scenario, cfg, &results, start.elapsed().as_secs_f64()), results)
}

pub fn summarise(scenario: &Scenario, cfg: &Config, results: &[FlightResult], wall_time_s: f64) -> Summary {
    let mut control = PhaseAccs::default();
    let mut as_estimated = PhaseAccs::default();
    let mut estimation = PhaseAccs::default();
    let mut tilt = PhaseTilts::default();
    let mut touch = ErrorAcc::default();
    let mut max_radial: f64 = 0.0;
    let mut vz_sum = 0.0;
    let mut failures = Vec::new();
    let mut no_drop = NoDropAudit::default();
    for (i, r) in results.iter().enumerate() {
        no_drop.add(&r.safety);
        control.merge(&r.control);
        as_estimated.merge(&r.control_as_estimated);
        estimation.merge(&r.estimation);
        tilt.merge(&r.commanded_tilt);
        if let Some(t) = r.touchdown {
            touch.add(t.offset_m.x, t.offset_m.y, 0.0, t.yaw_rad);
            max_radial = max_radial.max(t.offset_m.norm() * 100.0);
            vz_sum += t.vertical_speed_mps;
        }
        if let Some((phase, reason)) = &r.failure {
            failures.push(FailureRecord { flight: i, seed: r.seed, phase: phase.clone(), reason: reason.clone() });
        }
    }
    let t = touch.stats();
    let succeeded = results.iter().filter(|r| r.success).count();
    Summary {
        scenario: scenario.name.clone(),
        estimator: cfg.estimator.method,
        feed_forward: cfg.control.feed_forward,
        flights: results.len(),
        succeeded,
        success_rate: succeeded as f64 / results.len().max(1) as f64,
        sim_time_s: results.iter().map(|r| r.sim_time_s).sum(),
        wall_time_s,
        phases: by_phase(&control),
        phases_as_estimated: by_phase(&as_estimated),
        estimation: by_phase(&estimation),
        commanded_tilt: PHASES.iter().enumerate().map(|(i, p)| (p.to_string(), tilt.0[i].stats())).collect(),
        touchdown: TouchdownStats {
            samples: t.samples,
            mean: XyCm { x_cm: t.mean.x_cm, y_cm: t.mean.y_cm },
            std: XyCm { x_cm: t.std.x_cm, y_cm: t.std.y_cm },
            max_abs: XyCm { x_cm: t.max_abs.x_cm, y_cm: t.max_abs.y_cm },
            max_radial_cm: (max_radial * 100.0).round() / 100.0,
            mean_vertical_speed_mps: vz_sum / t.samples.max(1) as f64,
        },
        no_drop,
        failures,
    }
}

/// The paper's table layout: one row per phase, mean | std | max abs of x y z ψ.
pub fn table(s: &Summary) -> String {
    use std::fmt::Write;
    let mut out = String::new();
    let _ = writeln!(
        out,
        "{} — {} flights, estimator {:?}, feed-forward {}",
        s.scenario,
        s.flights,
        s.estimator,
        if s.feed_forward { "on" } else { "off" }
    );
    let _ = writeln!(out, "control error (true − desired), x y z in cm, ψ in degrees");
    let _ = writeln!(
        out,
        "{:<10} | {:>6} {:>6} {:>6} {:>6} | {:>6} {:>6} {:>6} {:>6} | {:>6} {:>6} {:>6} {:>6}",
        "phase", "x", "y", "z", "ψ", "σx", "σy", "σz", "σψ", "|x|", "|y|", "|z|", "|ψ|"
    );
    let row = |out: &mut String, name: &str, p: &PhaseStats| {
        let _ = writeln!(
            out,
            "{:<10} | {:>6.1} {:>6.1} {:>6.1} {:>6.1} | {:>6.1} {:>6.1} {:>6.1} {:>6.1} | {:>6.1} {:>6.1} {:>6.1} {:>6.1}",
            name,
            p.mean.x_cm,
            p.mean.y_cm,
            p.mean.z_cm,
            p.mean.yaw_deg,
            p.std.x_cm,
            p.std.y_cm,
            p.std.z_cm,
            p.std.yaw_deg,
            p.max_abs.x_cm,
            p.max_abs.y_cm,
            p.max_abs.z_cm,
            p.max_abs.yaw_deg
        );
    };
    for p in PHASES {
        row(&mut out, p, &s.phases[p]);
    }
    let t = &s.touchdown;
    let _ = writeln!(
        out,
        "{:<10} | {:>6.1} {:>6.1} {:>6} {:>6} | {:>6.1} {:>6.1} {:>6} {:>6} | {:>6.1} {:>6.1} {:>6} {:>6}   max radial {:.1} cm",
        "touchdown", t.mean.x_cm, t.mean.y_cm, "–", "", t.std.x_cm, t.std.y_cm, "–", "", t.max_abs.x_cm, t.max_abs.y_cm, "–", "", t.max_radial_cm
    );
    let _ = writeln!(out, "control error as the paper measures it (estimate − desired)");
    for p in PHASES {
        row(&mut out, p, &s.phases_as_estimated[p]);
    }
    let _ = writeln!(out, "estimation error (estimate − truth)");
    for p in PHASES {
        row(&mut out, p, &s.estimation[p]);
    }
    let _ = writeln!(out, "commanded tilt, degrees (pitch, roll)");
    let _ =
        writeln!(out, "{:<10} | {:>6} {:>6} | {:>6} {:>6} | {:>6} {:>6}", "phase", "θ", "φ", "σθ", "σφ", "|θ|", "|φ|");
    for p in PHASES {
        let t = &s.commanded_tilt[p];
        let _ = writeln!(
            out,
            "{:<10} | {:>6.1} {:>6.1} | {:>6.1} {:>6.1} | {:>6.1} {:>6.1}",
            p,
            t.mean.pitch_deg,
            t.mean.roll_deg,
            t.std.pitch_deg,
            t.std.roll_deg,
            t.max_abs.pitch_deg,
            t.max_abs.roll_deg
        );
    }
    let _ = writeln!(
        out,
        "success {}/{} ({:.1} %), {:.0} s simulated in {:.2} s wall ({:.0}× real time)",
        s.succeeded,
        s.flights,
        100.0 * s.success_rate,
        s.sim_time_s,
        s.wall_time_s,
        s.sim_time_s / s.wall_time_s.max(1e-9)
    );
    let d = &s.no_drop;
    let _ = writeln!(
        out,
        "no-drop audit, flights: motors stopped in the air {}, thrust cut in the air {}, motors left running on the deck {}",
        d.motor_stops_in_air, d.thrust_cuts_in_air, d.motors_left_running_on_deck
    );
    let mut reasons: std::collections::BTreeMap<String, usize> = Default::default();
    for f in &s.failures {
        *reasons.entry(format!("{}: {}", f.phase, f.reason)).or_default() += 1;
    }
    for (r, n) in reasons {
        let _ = writeln!(out, "  {n} × {r}");
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sim::flight::SafetyAudit;

    #[test]
    fn the_summary_counts_the_flights_that_broke_the_no_drop_rule() {
        let flight = |safety: SafetyAudit| FlightResult { success: true, safety, ..FlightResult::default() };
        let results = [
            flight(SafetyAudit::default()),
            flight(SafetyAudit { motor_stops_in_air: 2, thrust_cut_steps_in_air: 40, ..SafetyAudit::default() }),
            flight(SafetyAudit { thrust_cut_steps_in_air: 1, ..SafetyAudit::default() }),
            flight(SafetyAudit { motors_left_running_on_deck: true, ..SafetyAudit::default() }),
        ];
        let s = summarise(&Scenario::default(), &Config::default(), &results, 1.0);
        assert_eq!(
            s.no_drop,
            NoDropAudit { motor_stops_in_air: 1, thrust_cuts_in_air: 2, motors_left_running_on_deck: 1 }
        );
        assert!(table(&s).contains(
            "no-drop audit, flights: motors stopped in the air 1, thrust cut in the air 2, motors left running on the deck 1"
        ));
    }
}

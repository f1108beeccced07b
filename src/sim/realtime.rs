//! The simulated world stepped with the run's clock, for the daemon's sim backends and
//! for the hardware-in-the-loop bench. A tokio task on tokio's clock: in real time on a
//! running daemon, in simulated time under a paused runtime (tests fly whole missions in
//! a fraction of a second).

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};

use super::world::{Devices, World, PHYSICS_DT_S};

/// The simulated world following the run's clock.
pub struct SimWorld {
    pub world: Arc<Mutex<World>>,
    /// Set by the control loop without waiting for the world's lock.
    fast: Arc<AtomicBool>,
    task: tokio::task::JoinHandle<()>,
}

impl SimWorld {
    /// Starts stepping `world` on the current runtime; its time is seconds since `origin`.
    pub fn spawn(world: World, devices: Devices, origin: tokio::time::Instant) -> Self {
        let world = Arc::new(Mutex::new(world));
        let fast = Arc::new(AtomicBool::new(false));
        let (w, f) = (world.clone(), fast.clone());
        let task = tokio::spawn(async move {
            let mut ticker = tokio::time::interval(std::time::Duration::from_secs_f64(PHYSICS_DT_S));
            ticker.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Delay);
            loop {
                ticker.tick().await;
                let target = origin.elapsed().as_secs_f64();
                let mut world = w.lock().unwrap_or_else(|p| p.into_inner());
                world.carrier_fast = f.load(Ordering::Relaxed);
                // Half a step of slack: on a paused clock the tick lands exactly on the
                // step boundary, and rounding must not skip a step.
                while world.now_s + 0.5 * PHYSICS_DT_S < target {
                    world.step(&devices);
                }
            }
        });
        SimWorld { world, fast, task }
    }

    pub fn set_carrier_fast(&self, fast: bool) {
        self.fast.store(fast, Ordering::Relaxed);
    }

    pub fn stop(self) {
        self.task.abort();
    }
}

//! The simulated world stepped in real time on its own thread, for the daemon's sim
//! backends and for the hardware-in-the-loop bench.

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use super::world::{Devices, World};

/// The simulated world running in real time on its own thread.
pub struct SimWorld {
    pub world: Arc<Mutex<World>>,
    stop: Arc<AtomicBool>,
    /// Set by the control loop without waiting for the world's lock.
    fast: Arc<AtomicBool>,
    join: Option<JoinHandle<()>>,
}

impl SimWorld {
    pub fn spawn(world: World, devices: Devices, origin: Instant) -> std::io::Result<Self> {
        let world = Arc::new(Mutex::new(world));
        let stop = Arc::new(AtomicBool::new(false));
        let fast = Arc::new(AtomicBool::new(false));
        let (w, s, f) = (world.clone(), stop.clone(), fast.clone());
        let join = std::thread::Builder::new().name("irland-sim-world".into()).spawn(move || {
            while !s.load(Ordering::Relaxed) {
                let target = origin.elapsed().as_secs_f64();
                {
                    let mut world = w.lock().unwrap_or_else(|p| p.into_inner());
                    world.carrier_fast = f.load(Ordering::Relaxed);
                    while world.now_s < target {
                        world.step(&devices);
                    }
                }
                std::thread::sleep(Duration::from_micros(500));
            }
        })?;
        Ok(SimWorld { world, stop, fast, join: Some(join) })
    }

    pub fn set_carrier_fast(&self, fast: bool) {
        self.fast.store(fast, Ordering::Relaxed);
    }

    pub fn stop(mut self) {
        self.stop.store(true, Ordering::Relaxed);
        if let Some(j) = self.join.take() {
            let _ = j.join();
        }
    }
}

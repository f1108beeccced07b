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
    join: Option<JoinHandle<()>>,
}

impl SimWorld {
    pub fn spawn(world: World, devices: Devices, origin: Instant) -> std::io::Result<Self> {
        let world = Arc::new(Mutex::new(world));
        let stop = Arc::new(AtomicBool::new(false));
        let (w, s) = (world.clone(), stop.clone());
        let join = std::thread::Builder::new().name("irland-sim-world".into()).spawn(move || {
            while !s.load(Ordering::Relaxed) {
                let target = origin.elapsed().as_secs_f64();
                {
                    let mut world = w.lock().unwrap_or_else(|p| p.into_inner());
                    while world.now_s < target {
                        world.step(&devices);
                    }
                }
                std::thread::sleep(Duration::from_micros(500));
            }
        })?;
        Ok(SimWorld { world, stop, join: Some(join) })
    }

    pub fn set_carrier_fast(&self, fast: bool) {
        self.world.lock().unwrap_or_else(|p| p.into_inner()).carrier_fast = fast;
    }

    pub fn stop(mut self) {
        self.stop.store(true, Ordering::Relaxed);
        if let Some(j) = self.join.take() {
            let _ = j.join();
        }
    }
}

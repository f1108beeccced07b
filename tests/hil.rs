//! Hardware-in-the-loop end to end on one machine: the production daemon (autopilot on a
//! serial port, camera over UDP) flies the bench's simulated UAV through two real
//! pseudo-terminals joined by a relay, and loopback UDP.

use std::process::{Command, Stdio};
use std::time::Duration;

use tokio_serial::SerialPort;

/// Opens a pty pair and returns the master and the slave's path (the slave is closed so
/// that another process can open it).
fn pty() -> (tokio_serial::SerialStream, String) {
    let (master, slave) = tokio_serial::SerialStream::pair().unwrap();
    let name = slave.name().unwrap();
    drop(slave);
    (master, name)
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_daemon_flies_the_bench_over_a_serial_cable_and_udp() {
    let (daemon_end, daemon_path) = pty();
    let (bench_end, bench_path) = pty();
    // The "cable": bytes flow both ways between the two masters.
    let relay = tokio::spawn(async move {
        let (mut a, mut b) = (daemon_end, bench_end);
        loop {
            if tokio::io::copy_bidirectional(&mut a, &mut b).await.is_err() {
                tokio::time::sleep(Duration::from_millis(20)).await;
            }
        }
    });
    let udp = std::net::UdpSocket::bind("127.0.0.1:0").unwrap();
    let addr = udp.local_addr().unwrap();
    drop(udp);
    let exe = env!("CARGO_BIN_EXE_irland");
    let root = env!("CARGO_MANIFEST_DIR");
    let mut bench = Command::new(exe)
        .current_dir(root)
        .args(["hil", "--serial", &bench_path, "--frames-to", &addr.to_string(), "--duration-s", "45"])
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let daemon = Command::new(exe)
        .current_dir(root)
        .args(["run", "--config", "config/sim.toml"])
        .args(["--set", "autopilot.backend=\"asctec\"", "--set", &format!("autopilot.port=\"{daemon_path}\"")])
        .args(["--set", "camera.backend=\"udp\"", "--set", &format!("camera.udp_listen=\"{addr}\"")])
        .args(["--set", "daemon.max_run_s=44.0"])
        .output()
        .unwrap();
    let _ = Command::new("kill").args(["-INT", &bench.id().to_string()]).status();
    let bench_status = bench.wait().unwrap();
    relay.abort();
    let stderr = String::from_utf8_lossy(&daemon.stderr);
    assert!(daemon.status.success(), "daemon failed:\n{stderr}");
    for state in ["start", "departure", "tracking", "approach", "landing", "landed"] {
        assert!(stderr.contains(&format!("→ {state}")), "no {state}:\n{stderr}");
    }
    let mut out = String::new();
    std::io::Read::read_to_string(&mut bench.stdout.take().unwrap(), &mut out).unwrap();
    assert!(bench_status.success(), "{out}");
    assert!(out.contains("motors off"), "{out}");
    assert!(out.contains("last deck contact"), "{out}");
}

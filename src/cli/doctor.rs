//! `irland doctor`: what the board still lacks for the config, one line per check with
//! what to do about it. Nothing is changed: files are opened for reading or read-write
//! without writing, devices are only read (the PixArt's data register, the ADS1115's
//! config register, one telemetry poll to the autopilot).

use std::path::{Path, PathBuf};
use std::time::Duration;

use crate::config::{AutopilotBackend, CameraBackend, Config, FeedbackBackend, ServoBackend};

#[derive(Debug, clap::Args)]
pub struct DoctorArgs {
    #[arg(long, default_value = "/etc/irland/irland.toml")]
    pub config: PathBuf,
    /// Look for the system's files under this directory instead of `/` (tests, a mounted
    /// SD card).
    #[arg(long, default_value = "/")]
    pub root: PathBuf,
}

/// One check's outcome.
#[derive(Debug, Clone, PartialEq)]
pub struct Check {
    pub what: String,
    /// None: fine; otherwise the problem and its fix.
    pub problem: Option<String>,
}

impl Check {
    fn ok(what: impl Into<String>) -> Self {
        Check { what: what.into(), problem: None }
    }

    fn problem(what: impl Into<String>, why: impl Into<String>) -> Self {
        Check { what: what.into(), problem: Some(why.into()) }
    }
}

/// `path` (absolute, as the config names it) under `root`.
fn under(root: &Path, path: &Path) -> PathBuf {
    root.join(path.strip_prefix("/").unwrap_or(path))
}

/// The file exists and this process may open it read-write (opening writes nothing).
fn device(root: &Path, path: &Path, what: &str, fix: &str) -> Check {
    let p = under(root, path);
    let name = format!("{what} {}", path.display());
    if !p.exists() {
        return Check::problem(name, format!("does not exist: {fix}"));
    }
    match std::fs::OpenOptions::new().read(true).write(true).open(&p) {
        Ok(_) => Check::ok(name),
        Err(e) => Check::problem(name, format!("cannot be opened read-write ({e}): is the service user in its group?")),
    }
}

/// The I²C device at `address` answers a read of `register`.
fn i2c_answers(root: &Path, bus: &Path, address: u8, register: u8, what: &str) -> Check {
    use embedded_hal::i2c::I2c;
    let name = format!("{what} at {address:#04x} on {}", bus.display());
    let mut dev = match irland_hal::linux_i2c::LinuxI2c::open(under(root, bus)) {
        Ok(d) => d,
        Err(e) => return Check::problem(name, format!("bus not usable: {e}")),
    };
    let mut byte = [0u8; 1];
    match dev.write_read(address, &[register], &mut byte) {
        Ok(()) => Check::ok(name),
        Err(e) => Check::problem(name, format!("no answer ({e}): wiring, power, address")),
    }
}

fn pwm_checks(root: &Path, cfg: &Config, out: &mut Vec<Check>) {
    let (sysfs, chip) = match cfg.servos.backend {
        ServoBackend::Sysfs => (cfg.servos.sysfs_root.clone(), cfg.servos.sysfs_chip),
        ServoBackend::Rppal => ("/sys/class/pwm".into(), cfg.servos.rppal_pwmchip.unwrap_or(0) as u32),
        ServoBackend::Sim => return,
    };
    let chip_dir = sysfs.join(format!("pwmchip{chip}"));
    let name = format!("PWM chip {}", chip_dir.display());
    let dir = under(root, &chip_dir);
    if !dir.is_dir() {
        out.push(Check::problem(
            name,
            "missing: dtoverlay=pwm-2chan,pin=12,func=4,pin2=13,func2=4 in /boot/firmware/config.txt, reboot",
        ));
        return;
    }
    let npwm: u32 = std::fs::read_to_string(dir.join("npwm")).ok().and_then(|s| s.trim().parse().ok()).unwrap_or(0);
    let need = cfg.servos.pan_channel.max(cfg.servos.tilt_channel) + 1;
    out.push(if npwm >= need {
        Check::ok(format!("{name}: {npwm} channels"))
    } else {
        Check::problem(name.clone(), format!("{npwm} channels, the config needs {need}"))
    });
    out.push(device(root, &chip_dir.join("export"), "PWM export", "the udev rule systemd/99-irland-pwm.rules"));
}

fn serial_checks(root: &Path, cfg: &Config, out: &mut Vec<Check>) {
    let port = PathBuf::from(&cfg.autopilot.port);
    let check =
        device(root, &port, "autopilot serial port", "enable_uart=1 and dtoverlay=disable-bt (docs/hardware.md)");
    let usable = check.problem.is_none();
    out.push(check);
    if !usable {
        return;
    }
    let resolved = std::fs::canonicalize(under(root, &port)).unwrap_or_else(|_| port.clone());
    let leaf = resolved.file_name().map(|n| n.to_string_lossy().to_string()).unwrap_or_default();
    out.push(if leaf == "ttyS0" {
        Check::problem(
            format!("{} is {}", port.display(), resolved.display()),
            "the mini-UART (baud tied to the core clock): use /dev/ttyAMA0 with dtoverlay=disable-bt",
        )
    } else {
        Check::ok(format!("{} is not the mini-UART", port.display()))
    });
    out.push(autopilot_answers(&under(root, &port), cfg.autopilot.baud));
}

/// One LL_STATUS poll; a decodable answer within a second.
fn autopilot_answers(port: &Path, baud: u32) -> Check {
    use irland_hal::asctec::codec::{encode_poll, poll, VehicleDecoder, VehicleMessage};
    use std::io::{Read, Write};
    let name = format!("autopilot answers a poll at {baud} baud");
    let opened = tokio_serial::new(port.to_string_lossy(), baud).timeout(Duration::from_millis(100)).open();
    let mut p = match opened {
        Ok(p) => p,
        Err(e) => return Check::problem(name, format!("cannot open the port: {e}")),
    };
    if let Err(e) = p.write_all(&encode_poll(poll::LL_STATUS)) {
        return Check::problem(name, format!("write failed: {e}"));
    }
    let mut decoder = VehicleDecoder::default();
    let mut rx = bytes::BytesMut::new();
    let mut buf = [0u8; 128];
    let deadline = std::time::Instant::now() + Duration::from_secs(1);
    while std::time::Instant::now() < deadline {
        if let Ok(n) = p.read(&mut buf) {
            rx.extend_from_slice(&buf[..n]);
            while let Some(m) = decoder.decode(&mut rx) {
                if let VehicleMessage::LlStatus(_) = m {
                    return Check::ok(name);
                }
            }
        }
    }
    Check::problem(name, "no LL_STATUS within 1 s: LL Serial 0, CTS tied low, baud, the AutoPilot powered")
}

/// `name`'s line in an `/etc/passwd`- or `/etc/group`-style file.
fn entry(root: &Path, file: &str, name: &str) -> Option<String> {
    let text = std::fs::read_to_string(under(root, Path::new(file))).ok()?;
    text.lines().find(|l| l.split(':').next() == Some(name)).map(str::to_string)
}

fn account_checks(root: &Path, cfg: &Config, out: &mut Vec<Check>) {
    if entry(root, "/etc/passwd", "irland").is_none() {
        out.push(Check::problem("user irland", "missing: sudo useradd --system --no-create-home irland"));
        return;
    }
    out.push(Check::ok("user irland"));
    let mut groups = vec!["dialout"];
    if cfg.camera.backend == CameraBackend::Pixart || cfg.servos.feedback == FeedbackBackend::Ads1115 {
        groups.push("i2c");
    }
    if cfg.servos.backend != ServoBackend::Sim {
        groups.push("gpio");
    }
    for g in groups {
        let member = entry(root, "/etc/group", g)
            .map(|l| l.rsplit(':').next().unwrap_or("").split(',').any(|m| m.trim() == "irland"));
        out.push(match member {
            Some(true) => Check::ok(format!("irland in group {g}")),
            Some(false) => Check::problem(format!("irland in group {g}"), format!("no: sudo usermod -aG {g} irland")),
            None => Check::problem(format!("group {g}"), format!("missing: sudo groupadd --system {g}")),
        });
    }
}

fn unit_checks(root: &Path, out: &mut Vec<Check>) {
    let installed = ["/etc/systemd/system/irland.service", "/lib/systemd/system/irland.service"]
        .iter()
        .any(|p| under(root, Path::new(p)).exists());
    out.push(if installed {
        Check::ok("systemd unit irland.service installed")
    } else {
        Check::problem("systemd unit irland.service", "not installed: sudo apt install ./irland_<version>_arm64.deb")
    });
    let wants = under(root, Path::new("/etc/systemd/system/multi-user.target.wants/irland.service"));
    out.push(if wants.exists() {
        Check::ok("irland.service enabled")
    } else {
        Check::problem("irland.service enabled", "no: sudo systemctl enable irland")
    });
}

fn file_checks(root: &Path, cfg: &Config, out: &mut Vec<Check>) {
    use std::os::unix::fs::PermissionsExt;
    if let Some(key) = &cfg.groundstation.key_file {
        let name = format!("signing key {}", key.display());
        out.push(match std::fs::metadata(under(root, key)) {
            Err(e) => Check::problem(
                name,
                format!(
                    "unreadable ({e}): irland gcs key \"PASSPHRASE\" | sudo install -m 0640 -g irland /dev/stdin {}",
                    key.display()
                ),
            ),
            Ok(m) if m.permissions().mode() & 0o007 != 0 => {
                Check::problem(name, format!("others may read it: sudo chmod 0640 {}", key.display()))
            }
            Ok(_) => Check::ok(name),
        });
    }
    if let Some(dir) = &cfg.daemon.state_dir {
        let name = format!("state directory {}", dir.display());
        out.push(match std::fs::metadata(under(root, dir)) {
            Ok(m) if m.is_dir() && !m.permissions().readonly() => Check::ok(name),
            Ok(_) => Check::problem(name, "not a writable directory: the unit's StateDirectory=irland makes it"),
            Err(e) => Check::problem(name, format!("missing ({e}): the unit's StateDirectory=irland makes it")),
        });
    }
}

/// Every check the config needs, in the order a builder fixes them.
pub fn checks(cfg: &Config, root: &Path) -> Vec<Check> {
    let mut out = Vec::new();
    let uses_i2c = cfg.camera.backend == CameraBackend::Pixart || cfg.servos.feedback == FeedbackBackend::Ads1115;
    if cfg.camera.backend == CameraBackend::Pixart {
        let bus = cfg.camera.i2c_path.as_path();
        out.push(device(root, bus, "I²C bus", "dtparam=i2c_arm=on in /boot/firmware/config.txt, reboot"));
        out.push(i2c_answers(root, bus, irland_hal::camera::pixart::ADDRESS, 0x36, "PixArt camera"));
    }
    if cfg.servos.feedback == FeedbackBackend::Ads1115 {
        let bus = cfg.servos.ads1115_i2c_path.as_path();
        if !(uses_i2c && cfg.camera.backend == CameraBackend::Pixart && bus == cfg.camera.i2c_path) {
            out.push(device(root, bus, "I²C bus", "dtparam=i2c_arm=on in /boot/firmware/config.txt, reboot"));
        }
        out.push(i2c_answers(root, bus, 0x48, 0x01, "ADS1115"));
    }
    pwm_checks(root, cfg, &mut out);
    if cfg.autopilot.backend == AutopilotBackend::Asctec {
        serial_checks(root, cfg, &mut out);
    }
    account_checks(root, cfg, &mut out);
    unit_checks(root, &mut out);
    file_checks(root, cfg, &mut out);
    out
}

/// Prints the checks; exit status 0 only when every one passed, 2 when the config
/// cannot be read.
pub fn doctor(args: &DoctorArgs) -> std::process::ExitCode {
    let cfg = match Config::load(&args.config, &[]) {
        Ok(c) => c,
        Err(e) => {
            eprintln!("error: {e}");
            return std::process::ExitCode::from(2);
        }
    };
    let results = checks(&cfg, &args.root);
    for c in &results {
        match &c.problem {
            None => println!("ok       {}", c.what),
            Some(why) => println!("PROBLEM  {}: {why}", c.what),
        }
    }
    let problems = results.iter().filter(|c| c.problem.is_some()).count();
    println!("{} checks, {problems} problem{}", results.len(), if problems == 1 { "" } else { "s" });
    if problems == 0 {
        std::process::ExitCode::SUCCESS
    } else {
        std::process::ExitCode::FAILURE
    }
}

//! `irland gcs`: a small operator console for the bench — the same link QGroundControl
//! or MAVProxy would use, signed when given the key.

use std::path::PathBuf;
use std::time::Duration;

use anyhow::Context;
use mavlink::dialects::common::*;

use crate::groundstation::client::GcsClient;
use crate::groundstation::signing::SigningKey;
use crate::groundstation::telemetry::state_of_custom_mode;
use crate::groundstation::vehicle::FORCE_DISARM;

#[derive(Debug, clap::Args)]
pub struct GcsArgs {
    /// Where the vehicle is, in the `mavlink` address syntax. The default listens where
    /// the daemon's `udpout:…:14550` sends, like QGroundControl.
    #[arg(long, default_value = "udpin:0.0.0.0:14550")]
    pub connect: String,
    /// Signing key file (64 hex digits), as `groundstation.key_file` on the vehicle.
    #[arg(long)]
    pub key: Option<PathBuf>,
    /// How long to wait for the vehicle's heartbeat.
    #[arg(long, default_value_t = 5.0)]
    pub timeout_s: f64,
    #[command(subcommand)]
    pub action: GcsAction,
}

#[derive(Debug, clap::Subcommand)]
pub enum GcsAction {
    /// State, health and link counters, once.
    Status,
    /// Print state changes, messages and the position until interrupted.
    Watch {
        /// Stop after this long (0: until Ctrl-C).
        #[arg(long, default_value_t = 0.0)]
        duration_s: f64,
    },
    /// Start and climb to the tracking position (MAV_CMD_NAV_TAKEOFF).
    Takeoff,
    /// Approach and land (MAV_CMD_NAV_LAND).
    Approach,
    /// Back to tracking; the automatic approach continues (MAV_CMD_DO_GO_AROUND).
    Abort,
    /// Back to tracking and stay there (MAV_CMD_DO_PAUSE_CONTINUE, pause).
    Hold,
    /// Motors off on the deck (MAV_CMD_COMPONENT_ARM_DISARM). In the air irland hands the
    /// vehicle to the RC pilot instead (it never stops motors there); that needs --force.
    Disarm {
        #[arg(long)]
        force: bool,
    },
    /// Read or change parameters.
    #[command(subcommand)]
    Param(ParamAction),
    /// Print the signing key MAVProxy derives from PASSPHRASE (`signing key "PASSPHRASE"`)
    /// as the 64 hex digits a key file holds; nothing is sent.
    Key { passphrase: String },
}

#[derive(Debug, clap::Subcommand)]
pub enum ParamAction {
    List,
    Get { name: String },
    Set { name: String, value: f32 },
}

pub fn gcs(args: &GcsArgs) -> anyhow::Result<()> {
    let rt = tokio::runtime::Builder::new_current_thread().enable_all().build()?;
    rt.block_on(console(args))
}

fn state_name(hb: &HEARTBEAT_DATA) -> String {
    state_of_custom_mode(hb.custom_mode).map_or_else(|| format!("mode {}", hb.custom_mode), |s| s.name().to_string())
}

async fn console(args: &GcsArgs) -> anyhow::Result<()> {
    if let GcsAction::Key { passphrase } = &args.action {
        println!("{}", SigningKey::from_passphrase(passphrase).to_hex());
        return Ok(());
    }
    let key = args.key.as_deref().map(SigningKey::load).transpose()?;
    let mut c = GcsClient::connect(&args.connect, key.as_ref()).await?;
    let hb = c.wait_vehicle(Duration::from_secs_f64(args.timeout_s)).await?;
    let command = |cmd, p1: f32, p2: f32| (cmd, [p1, p2, 0.0, 0.0, 0.0, 0.0, 0.0]);
    let (cmd, params) = match &args.action {
        GcsAction::Status => return status(&mut c, &hb).await,
        GcsAction::Watch { duration_s } => return watch(&mut c, *duration_s).await,
        GcsAction::Param(p) => return param(&mut c, p).await,
        GcsAction::Takeoff => command(MavCmd::MAV_CMD_NAV_TAKEOFF, 0.0, 0.0),
        GcsAction::Approach => command(MavCmd::MAV_CMD_NAV_LAND, 0.0, 0.0),
        GcsAction::Abort => command(MavCmd::MAV_CMD_DO_GO_AROUND, 0.0, 0.0),
        GcsAction::Hold => command(MavCmd::MAV_CMD_DO_PAUSE_CONTINUE, 0.0, 0.0),
        GcsAction::Disarm { force } => {
            command(MavCmd::MAV_CMD_COMPONENT_ARM_DISARM, 0.0, if *force { FORCE_DISARM } else { 0.0 })
        }
        GcsAction::Key { .. } => return Ok(()), // answered before connecting
    };
    c.texts.clear();
    let result = c.command(cmd, params).await?;
    // The reason of a refusal arrives as a STATUSTEXT just before the acknowledgement.
    let _ = c.recv(Duration::from_millis(200)).await?;
    if result == MavResult::MAV_RESULT_ACCEPTED {
        println!("{cmd:?}: accepted");
        Ok(())
    } else {
        // Texts were cleared before the command: the vehicle's reason is the latest
        // refusal among them (a failsafe text may arrive in between), else the latest text.
        let why = c.texts.iter().rev().find(|t| t.contains(" refused: ")).or(c.texts.back()).cloned();
        anyhow::bail!("{cmd:?}: {result:?}{}", why.map(|w| format!(" ({w})")).unwrap_or_default())
    }
}

async fn status(c: &mut GcsClient, hb: &HEARTBEAT_DATA) -> anyhow::Result<()> {
    let armed = hb.base_mode.contains(MavModeFlag::MAV_MODE_FLAG_SAFETY_ARMED);
    let (sys, comp) = c.vehicle.unwrap_or_default();
    let booting = if hb.system_status == MavState::MAV_STATE_BOOT { " (booting)" } else { "" };
    println!("vehicle {sys}/{comp}: state {}, {}{booting}", state_name(hb), if armed { "armed" } else { "disarmed" });
    let st = c
        .wait_for(Duration::from_secs(2), |(_, _, m)| match m {
            MavMessage::SYS_STATUS(s) => Some(s.clone()),
            _ => None,
        })
        .await?
        .context("no SYS_STATUS from the vehicle")?;
    use MavSysStatusSensor as S;
    let health = |bits: S| if st.onboard_control_sensors_health.contains(bits) { "ok" } else { "FAULT" };
    let battery = if st.voltage_battery == u16::MAX {
        "unknown".into()
    } else {
        format!("{:.2} V", st.voltage_battery as f64 / 1000.0)
    };
    println!(
        "battery {battery}; camera {}, servos {}, autopilot link {}",
        health(S::MAV_SYS_STATUS_SENSOR_VISION_POSITION),
        health(S::MAV_SYS_STATUS_SENSOR_XY_POSITION_CONTROL),
        health(S::MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS)
    );
    println!(
        "link: {} malformed, {} refused for signature, {} rate-limited",
        st.errors_comm, st.errors_count1, st.errors_count2
    );
    let pos = c
        .wait_for(Duration::from_secs(1), |(_, _, m)| match m {
            MavMessage::LOCAL_POSITION_NED(p) => Some(p.clone()),
            _ => None,
        })
        .await?;
    if let Some(p) = pos {
        println!("position (NED from the pattern): {:+.2} {:+.2} {:+.2} m", p.x, p.y, p.z);
    }
    Ok(())
}

async fn watch(c: &mut GcsClient, duration_s: f64) -> anyhow::Result<()> {
    let until = (duration_s > 0.0).then(|| tokio::time::Instant::now() + Duration::from_secs_f64(duration_s));
    let mut last_state = None;
    let mut last_position = tokio::time::Instant::now();
    loop {
        if until.is_some_and(|u| tokio::time::Instant::now() >= u) {
            return Ok(());
        }
        let m = tokio::select! {
            m = c.recv(Duration::from_millis(500)) => m?,
            _ = tokio::signal::ctrl_c() => return Ok(()),
        };
        // Texts, chunks joined, as they complete.
        while let Some(text) = c.texts.pop_front() {
            println!("{text}");
        }
        match m.map(|m| m.2) {
            Some(MavMessage::HEARTBEAT(hb)) if hb.mavtype != MavType::MAV_TYPE_GCS => {
                let s = state_name(&hb);
                if last_state.as_ref() != Some(&s) {
                    println!("state {s}");
                    last_state = Some(s);
                }
            }
            Some(MavMessage::LOCAL_POSITION_NED(p)) if last_position.elapsed() >= Duration::from_secs(1) => {
                last_position = tokio::time::Instant::now();
                println!(
                    "position {:+.2} {:+.2} {:+.2} m, velocity {:+.2} {:+.2} {:+.2} m/s",
                    p.x, p.y, p.z, p.vx, p.vy, p.vz
                );
            }
            _ => {}
        }
    }
}

async fn param(c: &mut GcsClient, action: &ParamAction) -> anyhow::Result<()> {
    match action {
        ParamAction::List => {
            for (name, value) in c.param_list().await? {
                println!("{name:<16} {value}");
            }
        }
        ParamAction::Get { name } => println!("{name} = {}", c.param_get(name).await?),
        ParamAction::Set { name, value } => {
            c.texts.clear();
            let echoed = c.param_set(name, *value).await?;
            if echoed != *value {
                let _ = c.recv(Duration::from_millis(200)).await?;
                let why = c.texts.back().cloned().unwrap_or_else(|| "refused (a signed link needs --key)".into());
                anyhow::bail!("{name} stays {echoed}: {why}");
            }
            println!("{name} = {echoed}");
        }
    }
    Ok(())
}

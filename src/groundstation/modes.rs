//! irland's flight modes as the standard-modes messages describe them: every mission
//! state is a mode with its own name and a `custom_mode` number above 100, outside every
//! ArduPilot vehicle's mode table (whose numbers end at 29), so that a client guessing
//! from the vehicle type shows `Mode(103)` rather than another autopilot's name. The
//! modes that mean a command can be selected (`MAV_CMD_DO_SET_MODE`, `SET_MODE`,
//! `MAV_CMD_DO_SET_STANDARD_MODE`); they take the same path as the command.

use mavlink::dialects::common::*;

use super::telemetry::{custom_mode, state_of_custom_mode};
use crate::mission::{Command, State};

/// Every mode, in `AVAILABLE_MODES.mode_index` order (from 1).
pub const MODES: [State; 9] = State::ALL;

/// The standard mode a state amounts to, where one does.
fn standard_mode(state: State) -> MavStandardMode {
    match state {
        State::Start => MavStandardMode::MAV_STANDARD_MODE_TAKEOFF,
        State::Tracking => MavStandardMode::MAV_STANDARD_MODE_POSITION_HOLD,
        State::Approach | State::Landing => MavStandardMode::MAV_STANDARD_MODE_LAND,
        _ => MavStandardMode::MAV_STANDARD_MODE_NON_STANDARD,
    }
}

/// The command that selecting `state` means, if it can be selected.
fn command_of(state: State) -> Option<Command> {
    match state {
        State::Start => Some(Command::Takeoff),
        State::Tracking => Some(Command::Hold),
        State::Approach | State::Landing => Some(Command::Approach),
        _ => None,
    }
}

/// `AVAILABLE_MODES` for mode `index` (from 1).
pub fn available_mode(index: usize) -> Option<MavMessage> {
    let state = *MODES.get(index.checked_sub(1)?)?;
    let mut properties = MavModeProperty::empty();
    if command_of(state).is_none() {
        properties |= MavModeProperty::MAV_MODE_PROPERTY_NOT_USER_SELECTABLE;
    }
    Some(MavMessage::AVAILABLE_MODES(AVAILABLE_MODES_DATA {
        custom_mode: custom_mode(state),
        properties,
        number_modes: MODES.len() as u8,
        mode_index: index as u8,
        standard_mode: standard_mode(state),
        mode_name: state.name().into(),
    }))
}

/// `CURRENT_MODE` in `state`.
pub fn current_mode(state: State) -> MavMessage {
    MavMessage::CURRENT_MODE(CURRENT_MODE_DATA {
        custom_mode: custom_mode(state),
        intended_custom_mode: custom_mode(state),
        standard_mode: standard_mode(state),
    })
}

/// `AVAILABLE_MODES_MONITOR`: the set never changes while the daemon runs.
pub fn modes_monitor() -> MavMessage {
    MavMessage::AVAILABLE_MODES_MONITOR(AVAILABLE_MODES_MONITOR_DATA { seq: 0 })
}

/// The command a mode request means, or why it cannot be selected.
pub fn command_for_custom_mode(mode: u32) -> Result<Command, String> {
    let Some(state) = state_of_custom_mode(mode) else {
        return Err(format!("custom mode {mode} is not irland's (its modes are 100 to 108: docs/groundstation.md)"));
    };
    command_of(state).ok_or_else(|| format!("mode {} cannot be selected", state.name()))
}

/// The command a standard mode means, or why it cannot be selected.
pub fn command_for_standard_mode(mode: u32) -> Result<Command, String> {
    use MavStandardMode as M;
    [(M::MAV_STANDARD_MODE_TAKEOFF, Command::Takeoff), (M::MAV_STANDARD_MODE_LAND, Command::Approach)]
        .into_iter()
        .chain([(M::MAV_STANDARD_MODE_POSITION_HOLD, Command::Hold)])
        .find(|(m, _)| *m as u32 == mode)
        .map(|(_, c)| c)
        .ok_or_else(|| format!("standard mode {mode} is not one irland flies (take-off, position hold, land)"))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_state_is_a_named_mode_outside_the_ardupilot_tables() {
        for i in 1..=MODES.len() {
            let Some(MavMessage::AVAILABLE_MODES(m)) = available_mode(i) else { panic!("mode {i}") };
            assert!(m.custom_mode >= 100, "{}", m.custom_mode);
            assert_eq!(m.mode_name.to_str().unwrap(), MODES[i - 1].name());
            assert_eq!(state_of_custom_mode(m.custom_mode), Some(MODES[i - 1]));
        }
        assert!(available_mode(0).is_none() && available_mode(10).is_none());
        assert_eq!(command_for_custom_mode(custom_mode(State::Approach)), Ok(Command::Approach));
        assert_eq!(command_for_custom_mode(custom_mode(State::Tracking)), Ok(Command::Hold));
        assert!(command_for_custom_mode(9).unwrap_err().contains("not irland's"), "ArduCopter's LAND");
        assert!(command_for_custom_mode(custom_mode(State::Lost)).is_err());
        assert_eq!(command_for_standard_mode(MavStandardMode::MAV_STANDARD_MODE_LAND as u32), Ok(Command::Approach));
        assert!(command_for_standard_mode(MavStandardMode::MAV_STANDARD_MODE_ORBIT as u32).is_err());
    }
}

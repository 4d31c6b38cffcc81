//! Foot pedals to demonstration commands (MTM backends). The clutch pedal itself is the
//! mapping's (held: the robot holds, the master moves); on top of that:
//! - pressing the operator-present pedal (coag) while no demonstration is recorded starts one,
//!   so engaging the master is also the start of the demonstration;
//! - a double tap of the clutch (two presses within `DOUBLE_TAP_SECS`) while recording stops
//!   the demonstration and saves it (each tap only clutches for its length, which moves
//!   nothing).
//!
//! Success ends a demonstration by itself (the recorder's automatic success).

use std::time::Instant;

use super::input::PedalState;
use crate::ui::UiCommand;

/// Two clutch presses this close together are a double tap.
pub const DOUBLE_TAP_SECS: f64 = 0.6;

/// Turns pedal edges into commands.
#[derive(Clone, Debug, Default)]
pub struct PedalGestures {
    last: PedalState,
    last_clutch_press: Option<Instant>,
}

impl PedalGestures {
    /// The pedals now, and whether a demonstration is being recorded; at most one command.
    pub fn update(
        &mut self,
        now: Instant,
        pedals: PedalState,
        recording: bool,
    ) -> Option<UiCommand> {
        let coag_pressed = pedals.operator_present && !self.last.operator_present;
        let clutch_pressed = pedals.clutch && !self.last.clutch;
        self.last = pedals;
        if coag_pressed && !recording {
            return Some(UiCommand::StartRecording);
        }
        if clutch_pressed {
            let double = self
                .last_clutch_press
                .is_some_and(|t| now.saturating_duration_since(t).as_secs_f64() <= DOUBLE_TAP_SECS);
            if double {
                self.last_clutch_press = None;
                if recording {
                    return Some(UiCommand::StopRecording);
                }
            } else {
                self.last_clutch_press = Some(now);
            }
        }
        None
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::time::Duration;

    fn pedals(clutch: bool, operator_present: bool) -> PedalState {
        PedalState {
            clutch,
            operator_present,
        }
    }

    #[test]
    fn coag_starts_and_a_clutch_double_tap_stops() {
        let t0 = Instant::now();
        let at = |ms: u64| t0 + Duration::from_millis(ms);
        let mut g = PedalGestures::default();
        assert_eq!(g.update(at(0), pedals(false, false), false), None);
        // coag down: start
        assert_eq!(
            g.update(at(100), pedals(false, true), false),
            Some(UiCommand::StartRecording)
        );
        // held: nothing more
        assert_eq!(g.update(at(150), pedals(false, true), true), None);
        // one clutch press (a reposition): nothing
        assert_eq!(g.update(at(1000), pedals(true, true), true), None);
        assert_eq!(g.update(at(1900), pedals(false, true), true), None);
        // a second press 2 s later is not a double tap
        assert_eq!(g.update(at(3000), pedals(true, true), true), None);
        assert_eq!(g.update(at(3100), pedals(false, true), true), None);
        // ... but one 0.3 s after it is: stop
        assert_eq!(
            g.update(at(3300), pedals(true, true), true),
            Some(UiCommand::StopRecording)
        );
        assert_eq!(g.update(at(3400), pedals(false, true), false), None);
        // lifting and pressing coag again starts the next one
        assert_eq!(g.update(at(4000), pedals(false, false), false), None);
        assert_eq!(
            g.update(at(4500), pedals(false, true), false),
            Some(UiCommand::StartRecording)
        );
        // coag pressed again while recording does not restart
        assert_eq!(g.update(at(5000), pedals(false, false), true), None);
        assert_eq!(g.update(at(5100), pedals(false, true), true), None);
    }
}

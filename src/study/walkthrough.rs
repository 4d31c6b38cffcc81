//! One person's trials in the study's seeded order, as the operator window walks them through:
//! a rest break where the study file asks for one (a countdown; the continue key ends it), then
//! the trial is set up and waits for the first input motion, runs until success held or a
//! give-up (the give-up key, or `give_up_after_secs` of control steps from the first motion),
//! and the next one follows. Pure logic: whoever owns the session applies what it returns.

use super::config::{PlannedTrial, Schedule, StudyConfig};
use crate::env::CONTROL_RATE_HZ;

/// Where the walk-through stands.
#[derive(Clone, Debug, PartialEq)]
pub enum Phase {
    /// A rest break before the current trial: seconds left on the countdown (0: over; the
    /// continue key goes on either way).
    Rest { remaining_s: f64 },
    /// The current trial is set up and waits for the first input motion.
    Ready,
    /// The current trial runs: control steps since the first motion.
    Running { steps: usize },
    /// Every trial is done.
    Done,
}

impl Phase {
    pub fn label(&self) -> &'static str {
        match self {
            Phase::Rest { .. } => "rest",
            Phase::Ready => "ready",
            Phase::Running { .. } => "running",
            Phase::Done => "done",
        }
    }
}

/// How a trial ended.
#[derive(Clone, Debug, PartialEq)]
pub enum TrialEnd {
    /// The task's check held for its hold steps.
    Success,
    /// Given up, with the reason.
    GiveUp(String),
}

/// One operator's walk through a study.
#[derive(Clone, Debug)]
pub struct Walkthrough {
    trials: Vec<PlannedTrial>,
    current: usize,
    phase: Phase,
    give_up_steps: usize,
    give_up_after_secs: f64,
}

impl Walkthrough {
    /// `operator`'s trials of the study's schedule; an unknown operator is an error naming the
    /// known ones.
    pub fn new(config: &StudyConfig, operator: &str) -> Result<Walkthrough, String> {
        if config.operator(operator).is_none() {
            let known: Vec<&str> = config.operators.iter().map(|o| o.id.as_str()).collect();
            return Err(format!(
                "the study has no operator '{operator}' (it has {})",
                known.join(", ")
            ));
        }
        let trials: Vec<PlannedTrial> = Schedule::new(config)
            .trials
            .into_iter()
            .filter(|t| t.operator == operator)
            .collect();
        let give_up_after_secs = config.study.give_up_after_secs;
        let mut walkthrough = Walkthrough {
            trials,
            current: 0,
            phase: Phase::Done,
            give_up_steps: (give_up_after_secs * CONTROL_RATE_HZ).ceil().max(1.0) as usize,
            give_up_after_secs,
        };
        walkthrough.phase = walkthrough.phase_for_current();
        Ok(walkthrough)
    }

    fn phase_for_current(&self) -> Phase {
        match self.trials.get(self.current) {
            None => Phase::Done,
            Some(t) if t.rest_before_secs > 0.0 => Phase::Rest {
                remaining_s: t.rest_before_secs,
            },
            Some(_) => Phase::Ready,
        }
    }

    pub fn phase(&self) -> &Phase {
        &self.phase
    }

    /// The trial now resting before, waiting or running (None when done).
    pub fn current(&self) -> Option<&PlannedTrial> {
        self.trials.get(self.current)
    }

    /// (k, N): the current trial is the k-th (from 1) of this operator's N.
    pub fn position(&self) -> (usize, usize) {
        ((self.current + 1).min(self.trials.len()), self.trials.len())
    }

    pub fn trials(&self) -> &[PlannedTrial] {
        &self.trials
    }

    /// Trials finished so far.
    pub fn done(&self) -> usize {
        self.current
    }

    /// Control steps after the first motion at which a trial is given up.
    pub fn give_up_steps(&self) -> usize {
        self.give_up_steps
    }

    /// The trial to set up now, when the walk-through has just entered `Ready` (at the start,
    /// after a rest, after a trial). The caller resets the env and the input for it.
    pub fn needs_setup(&self) -> Option<&PlannedTrial> {
        match self.phase {
            Phase::Ready => self.current(),
            _ => None,
        }
    }

    /// Counts a rest break down by `dt_s` seconds of wall time.
    pub fn tick(&mut self, dt_s: f64) {
        if let Phase::Rest { remaining_s } = &mut self.phase {
            *remaining_s = (*remaining_s - dt_s.max(0.0)).max(0.0);
        }
    }

    /// The continue key: ends a rest break (the trial is then to be set up). True when it did.
    pub fn continue_key(&mut self) -> bool {
        if matches!(self.phase, Phase::Rest { .. }) {
            self.phase = Phase::Ready;
            return true;
        }
        false
    }

    /// The first input motion of the trial waiting for it: it starts.
    pub fn first_motion(&mut self) {
        if self.phase == Phase::Ready {
            self.phase = Phase::Running { steps: 0 };
        }
    }

    /// A control step of the running trial closed; `success_held` when the task's check has
    /// now held for its hold steps. Returns the trial's end when this step ends it.
    pub fn step(&mut self, success_held: bool) -> Option<TrialEnd> {
        let Phase::Running { steps } = &mut self.phase else {
            return None;
        };
        *steps += 1;
        if success_held {
            Some(TrialEnd::Success)
        } else if *steps >= self.give_up_steps {
            Some(TrialEnd::GiveUp(format!(
                "no success within {} s",
                self.give_up_after_secs
            )))
        } else {
            None
        }
    }

    /// The give-up key, while a trial waits or runs.
    pub fn give_up_key(&mut self) -> Option<TrialEnd> {
        matches!(self.phase, Phase::Ready | Phase::Running { .. })
            .then(|| TrialEnd::GiveUp("given up by the operator".into()))
    }

    /// The current trial's row is written: on to the next (a rest, or ready), or done.
    pub fn trial_finished(&mut self) {
        if matches!(self.phase, Phase::Ready | Phase::Running { .. }) {
            self.current += 1;
            self.phase = self.phase_for_current();
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn config(text_extra: &str) -> StudyConfig {
        let text = format!(
            r#"
[study]
name = "walk"
seed = 3
trials_per_cell = 2
give_up_after_secs = 1.0
{text_extra}
[[operators]]
id = "P1"
[[operators]]
id = "P2"
[[interfaces]]
id = "keys"
kind = "keyboard"
[[interfaces]]
id = "puck"
kind = "spacemouse"
[[tasks]]
name = "lift"
"#
        );
        StudyConfig::from_toml_str(&text, "walk.toml").unwrap()
    }

    #[test]
    fn walks_one_operators_trials_in_schedule_order_with_rests() {
        let config =
            config("[rest]\nevery_trials = 0\nbetween_interfaces = true\nduration_secs = 30\n");
        let mut walk = Walkthrough::new(&config, "P2").unwrap();
        let expected: Vec<PlannedTrial> = Schedule::new(&config)
            .trials
            .into_iter()
            .filter(|t| t.operator == "P2")
            .collect();
        assert_eq!(walk.trials(), &expected[..]);
        assert_eq!(walk.position(), (1, 4));
        // 2 interfaces x 1 task x 2 trials; a rest where the interface changes (blocked)
        assert_eq!(walk.give_up_steps(), 20);
        let mut seen = Vec::new();
        let mut rests = 0;
        while *walk.phase() != Phase::Done {
            if let Phase::Rest { remaining_s } = walk.phase().clone() {
                assert_eq!(remaining_s, 30.0);
                rests += 1;
                // the countdown runs on wall time and stops at zero; nothing to set up yet
                walk.tick(12.5);
                assert_eq!(*walk.phase(), Phase::Rest { remaining_s: 17.5 });
                walk.tick(100.0);
                assert_eq!(*walk.phase(), Phase::Rest { remaining_s: 0.0 });
                assert!(walk.needs_setup().is_none());
                // the give-up key does nothing during a rest, the continue key ends it
                assert_eq!(walk.give_up_key(), None);
                assert!(walk.continue_key());
            }
            let trial = walk.needs_setup().expect("ready after a rest").clone();
            // steps before the first motion do not count
            assert_eq!(walk.step(false), None);
            walk.first_motion();
            assert_eq!(*walk.phase(), Phase::Running { steps: 0 });
            assert!(!walk.continue_key());
            seen.push(trial);
            walk.trial_finished();
        }
        assert_eq!(seen, expected);
        assert_eq!(rests, 1);
        assert_eq!(walk.done(), 4);
        assert_eq!(walk.current(), None);
        assert_eq!(walk.position(), (4, 4));
    }

    #[test]
    fn trials_end_at_success_held_the_give_up_key_or_the_timeout() {
        let config = config("[rest]\nevery_trials = 1\nduration_secs = 5\n");
        let mut walk = Walkthrough::new(&config, "P1").unwrap();
        // every_trials = 1: a rest before each trial but the first
        assert_eq!(*walk.phase(), Phase::Ready);
        walk.first_motion();
        for _ in 0..5 {
            assert_eq!(walk.step(false), None);
        }
        assert_eq!(walk.step(true), Some(TrialEnd::Success));
        walk.trial_finished();
        assert_eq!(*walk.phase(), Phase::Rest { remaining_s: 5.0 });
        assert!(walk.continue_key());
        // the give-up key works before the first motion too
        assert_eq!(
            walk.give_up_key(),
            Some(TrialEnd::GiveUp("given up by the operator".into()))
        );
        walk.trial_finished();
        assert!(walk.continue_key());
        // 1 s at 20 Hz: the 20th step after the first motion gives up
        walk.first_motion();
        for _ in 0..19 {
            assert_eq!(walk.step(false), None);
        }
        assert_eq!(
            walk.step(false),
            Some(TrialEnd::GiveUp("no success within 1 s".into()))
        );
        walk.trial_finished();
        assert_eq!(walk.position(), (4, 4));
        assert!(walk.continue_key());
        walk.trial_finished();
        assert_eq!(*walk.phase(), Phase::Done);
        // nothing moves a finished walk-through
        walk.first_motion();
        assert_eq!(walk.step(true), None);
        assert_eq!(walk.give_up_key(), None);
        assert!(!walk.continue_key());
        walk.trial_finished();
        assert_eq!(walk.done(), 4);
    }

    #[test]
    fn an_unknown_operator_is_refused_by_name() {
        let e = Walkthrough::new(&config(""), "P9").unwrap_err();
        assert!(e.contains("'P9'") && e.contains("P1, P2"), "{e}");
    }
}

//! The session thread (`operator-session`): the `operate::Session` (env + input on the wall
//! clock, the newest target at every 2 ms substep), ticked to each control-step boundary so the
//! recorder sees every step's start, the demonstration recorder, pedal gestures, and what the
//! window draws, published a little faster than the monitor refreshes.

use std::path::PathBuf;
use std::sync::mpsc::{Receiver, TryRecvError};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use super::input::{self, InputKind, KeyLog, SharedKeyboard};
use super::pedals::PedalGestures;
use super::study::{self as app_study, StudyRun};
use super::{Published, Request, SessionError, SessionOptions, SessionSummary, load_task};
use crate::demo::{EpisodeEnd, Recorder, RecorderConfig, RecorderState, StepEvent};
use crate::env::env_args;
use crate::env::{CONTROL_RATE_HZ, Env, EnvConfig, SUBSTEPS_PER_CONTROL_STEP};
use crate::operate::{
    ControlStepReport, IdleSteps, OperateConfig, OperatorInput, SUBSTEP, Session as OperateSession,
};
use crate::record::dataset::WriterOptions;
use crate::spatial::Se3;
use crate::study::trial::{MASTER_STREAM_COLUMNS, MasterStream};
use crate::study::walkthrough::{Phase, TrialEnd};
use crate::tasks::{self, BodyId};
use crate::teleop::delta::keyboard::Key;
use crate::ui::{OperatorView, RealTime, RecordingState, UiCommand};

/// Master samples kept between two control steps (50 ms; a 1 kHz master sends 50).
const MASTER_TRACE_CAPACITY: usize = 8192;
/// The window is sent a new picture of the session this often.
const PUBLISH_PERIOD: Duration = Duration::from_millis(8);
/// Image observations of recorded demonstrations (robomimic's two cameras).
const DATASET_CAMERAS: [&str; 2] = ["agentview", "robot0_eye_in_hand"];
const DATASET_IMAGE_SIZE: u32 = 84;

/// What a rebuild goes on with.
struct Rebuilt {
    env: Env,
    input: OperatorInput,
    /// A new input device (and its keyboard handle), when it changed.
    input_kind: Option<(InputKind, Option<SharedKeyboard>)>,
    error: Option<String>,
}

impl Rebuilt {
    fn new(env: Env, input: OperatorInput) -> Rebuilt {
        Rebuilt {
            env,
            input,
            input_kind: None,
            error: None,
        }
    }
}

pub(super) struct Runner {
    options: SessionOptions,
    env_config: EnvConfig,
    operate_config: OperateConfig,
    /// Always Some outside `rebuild`.
    session: Option<OperateSession>,
    keyboard: Option<SharedKeyboard>,
    keys: KeyLog,
    /// The web input's pairing as last shown (made again when the URL changes).
    pairing: Option<std::sync::Arc<crate::ui::PairingView>>,
    recorder: Option<Recorder>,
    /// The step now running was observed by the recorder at its start.
    observed: bool,
    /// Idle steps of the current episode (clutched throughout, no-ops): a study's
    /// demonstrations leave them out unless `study.record_idle_steps` (as `study simulate`'s do).
    idle_steps: IdleSteps,
    /// Idle steps left out of the current trial's demonstration.
    idle_steps_left_out: usize,
    pedals: PedalGestures,
    status: String,
    outcome: RecordingState,
    success: bool,
    success_streak: u32,
    control_steps: u64,
    episodes: u64,
    key_count: u64,
    demos_written: u64,
    attempts_rejected: u64,
    last_control_step: Option<Instant>,
    episode_start_gripper_m: [f64; 3],
    scene_version: u64,
    started: Instant,
    /// The study being walked through, if any.
    study: Option<StudyRun>,
    last_loop: Instant,
    /// A master input's samples on the session clock (seconds since `started`): the rows of
    /// the demonstration's `input_stream`, and during an mtm study trial its master record
    /// (None for a delta device).
    master_stream: Option<MasterStream>,
}

fn position(se3: &Se3) -> [f64; 3] {
    se3.translation.into()
}

/// A master stream starting from the link's newest state (the gripper open if none yet).
fn master_stream_now(link: &crate::teleop::InputLink) -> MasterStream {
    let snapshot = link.snapshot();
    MasterStream::new(
        snapshot
            .pose
            .map_or([0.0; 3], |p| position(&p.base_from_tip)),
        snapshot.gripper.map_or(1.0, |g| g.angle_rad),
        snapshot.clutch_pressed,
        snapshot.operator_present,
    )
}

impl Runner {
    pub(super) fn new(options: SessionOptions) -> Result<Runner, SessionError> {
        let study = match options.study.clone() {
            Some(study) => Some(StudyRun::new(study).map_err(SessionError::Study)?),
            None => None,
        };
        let spec = match &study {
            Some(study) => {
                let first = study
                    .walk
                    .trials()
                    .first()
                    .ok_or_else(|| SessionError::Study("the operator has no trials".into()))?;
                crate::study::simulate::load_task(&first.task, &study.options.study_dir)
                    .map_err(SessionError::Task)?
            }
            None => load_task(&options.task)?,
        };
        // a study's own gripper rule (`[study] gripper_action`), else ds4d's opening target
        let env_config = match &study {
            Some(study) => crate::study::simulate::study_env_config(&study.options.config),
            None => EnvConfig::default(),
        };
        let env = Env::new(spec, env_config.clone(), options.seed)?;
        let (input, keyboard) =
            input::open_input(options.input, &options.teleop, options.sensitivity)
                .map_err(SessionError::Input)?;
        let operate_config = OperateConfig {
            camera: options.mapping_camera.clone(),
            // a stall of up to two control steps is caught up; longer ones are given up
            max_catch_up_substeps: 2 * SUBSTEPS_PER_CONTROL_STEP,
            // a study's own (`[study] master_goal`), else the lowest-latency path
            master_goal: study
                .as_ref()
                .map(|s| s.options.config.study.master_goal)
                .unwrap_or_default(),
            ..OperateConfig::default()
        };
        #[allow(unused_mut)]
        let mut session = OperateSession::new(env, input, &operate_config)
            .map_err(|e| SessionError::Input(e.to_string()))?;
        if let Some(publish) = &options.publish {
            session
                .publish(publish, &options.teleop.backend.ros)
                .map_err(|e| SessionError::Input(e.to_string()))?;
        }
        let episode_start_gripper_m = position(&session.env().world_from_gripper());
        let mut runner = Runner {
            options,
            env_config,
            operate_config,
            session: Some(session),
            keyboard,
            keys: KeyLog::default(),
            pairing: None,
            recorder: None,
            observed: false,
            idle_steps: IdleSteps::default(),
            idle_steps_left_out: 0,
            pedals: PedalGestures::default(),
            status: String::new(),
            outcome: RecordingState::Off,
            success: false,
            success_streak: 0,
            control_steps: 0,
            episodes: 1,
            key_count: 0,
            demos_written: 0,
            attempts_rejected: 0,
            last_control_step: None,
            episode_start_gripper_m,
            scene_version: 0,
            started: Instant::now(),
            study,
            last_loop: Instant::now(),
            master_stream: None,
        };
        runner.start_master_trace();
        if runner.study.is_some() {
            runner.study_setup();
        }
        Ok(runner)
    }

    fn session(&self) -> &OperateSession {
        self.session
            .as_ref()
            .expect("the session is only taken inside rebuild")
    }

    fn session_mut(&mut self) -> &mut OperateSession {
        self.session
            .as_mut()
            .expect("the session is only taken inside rebuild")
    }

    fn env(&self) -> &Env {
        self.session().env()
    }

    /// Runs until the window asks to stop (or goes away); publishes as it goes.
    pub(super) fn run(mut self, requests: Receiver<Request>, shared: Arc<Mutex<Published>>) {
        let mut last_publish: Option<Instant> = None;
        loop {
            loop {
                match requests.try_recv() {
                    Ok(Request::Key(name)) => self.key(&name),
                    Ok(Request::Command(command)) => self.apply(command),
                    Ok(Request::Stop) | Err(TryRecvError::Disconnected) => {
                        self.finish(&shared);
                        return;
                    }
                    Err(TryRecvError::Empty) => break,
                }
            }
            let now = Instant::now();
            let dt_s = now.saturating_duration_since(self.last_loop).as_secs_f64();
            self.last_loop = now;
            if let Some(study) = self.study.as_mut() {
                study.walk.tick(dt_s);
            }
            if let Err(error) = self.advance(Instant::now()) {
                self.status = error;
            }
            let now = Instant::now();
            if last_publish.is_none_or(|t| now.saturating_duration_since(t) >= PUBLISH_PERIOD) {
                last_publish = Some(now);
                self.publish(&shared, now);
            }
            self.session().sleep_until_due();
        }
    }

    fn finish(&mut self, shared: &Arc<Mutex<Published>>) {
        if let Some(recorder) = self.recorder.take() {
            if recorder.state() == RecorderState::Recording {
                self.status = "the window closed during a demonstration: kept as rejected".into();
            }
            let mut recorder = recorder;
            let _ = recorder.discard("the window closed before success");
            // finish returns every report of the recorder; the first `seen` are counted
            let seen = recorder.reports().len();
            match recorder.finish() {
                Ok((reports, _)) => self.count_writes(reports.get(seen..).unwrap_or(&[])),
                Err(error) => self.status = format!("dataset: {error}"),
            }
        }
        self.publish(shared, Instant::now());
    }

    /// Ticks the session up to `now`, stopping at each control-step boundary so the recorder
    /// observes the state every step starts from.
    fn advance(&mut self, now: Instant) -> Result<(), String> {
        loop {
            let in_step = self.env().substeps_in_control_step();
            if in_step == 0 && !self.observed {
                let session = self.session.as_ref().expect("session");
                if let Some(recorder) = self.recorder.as_mut()
                    && recorder.state() != RecorderState::Idle
                {
                    recorder
                        .observe_before(session.env())
                        .map_err(|e| format!("recorder: {e}"))?;
                    self.observed = true;
                }
            }
            let remaining = SUBSTEPS_PER_CONTROL_STEP.saturating_sub(in_step).max(1);
            let boundary = self.session().next_substep_due() + SUBSTEP * (remaining as u32 - 1);
            let until = now.min(boundary);
            let tick = self.session_mut().tick(until).map_err(|e| e.to_string())?;
            for report in &tick.reports {
                self.on_report(report)?;
            }
            if tick.substeps == 0 || until >= now {
                return Ok(());
            }
        }
    }

    /// A master input keeps a trace of its accepted samples, taken every control step.
    fn start_master_trace(&mut self) {
        self.master_stream = self.session().teleop().map(|teleop| {
            let link = teleop.device().link();
            link.set_trace(Some(MASTER_TRACE_CAPACITY));
            master_stream_now(link)
        });
    }

    /// Takes the master's samples of the step now ending: rows of the demonstration's
    /// `input_stream` (receive times on the recorder's clock) and, during an mtm study trial,
    /// the trial's samples; before the trial's first motion, tells the recorder when the
    /// master moved.
    fn take_master_samples(&mut self) -> Result<(), String> {
        let Some(stream) = self.master_stream.as_mut() else {
            return Ok(());
        };
        let Some(teleop) = self.session.as_ref().and_then(|s| s.teleop()) else {
            return Ok(());
        };
        let (samples, dropped) = teleop.device().link().take_trace();
        if dropped > 0 {
            self.status =
                format!("{dropped} master samples were not recorded (the session stalled)");
        }
        for sample in &samples {
            let wall_time_s = sample
                .received_at
                .saturating_duration_since(self.started)
                .as_secs_f64();
            if let Some(row) = stream.note(wall_time_s, &sample.input)
                && let Some(recorder) = self.recorder.as_mut()
            {
                recorder
                    .push_input(&row)
                    .map_err(|e| format!("recorder: {e}"))?;
            }
        }
        let trial = self
            .study
            .as_ref()
            .filter(|study| study.master_origin_s.is_some());
        match trial {
            // outside a master trial only the state is kept; the rows went to the recorder
            None => stream.restart(),
            Some(study) => {
                if *study.walk.phase() == Phase::Ready
                    && stream.moved_since_restart()
                    && let Some(recorder) = self.recorder.as_mut()
                {
                    recorder.input_moved();
                }
            }
        }
        Ok(())
    }

    /// Seconds of the session clock (`started`) at which the next control step begins.
    fn next_step_start_s(&self) -> f64 {
        self.session()
            .next_substep_due()
            .saturating_duration_since(self.started)
            .as_secs_f64()
    }

    fn on_report(&mut self, report: &ControlStepReport) -> Result<(), String> {
        self.take_master_samples()?;
        let now = Instant::now();
        self.control_steps += 1;
        self.last_control_step = Some(now);
        self.success = report.info.success;
        self.success_streak = if report.info.success {
            self.success_streak + 1
        } else {
            0
        };
        if report.info.diverged {
            self.status = "the simulation diverged: the episode restarted".into();
        }
        let observed = std::mem::take(&mut self.observed);
        let wall_time_s = now.saturating_duration_since(self.started).as_secs_f64();
        let session = self.session.as_ref().expect("session");
        let mut ended = None;
        let mut event = StepEvent::NotRecording;
        if report.step_index == 0 {
            self.idle_steps = IdleSteps::default();
            self.idle_steps_left_out = 0;
        }
        let idle = self.idle_steps.is_idle(report);
        // a study leaves idle steps out of its demonstrations (never a step that succeeds or
        // diverges: the recorder's success streak and rejection need those)
        let leave_out = idle
            && !report.info.success
            && !report.info.diverged
            && self
                .study
                .as_ref()
                .is_some_and(|s| !s.options.config.study.record_idle_steps)
            && self
                .recorder
                .as_ref()
                .is_some_and(|r| r.state() == RecorderState::Recording);
        if leave_out {
            self.idle_steps_left_out += 1;
        }
        if observed
            && !leave_out
            && let Some(recorder) = self.recorder.as_mut()
        {
            event = recorder
                .record_step(
                    session.env(),
                    report.action_delta,
                    report.action_abs,
                    &report.info,
                    wall_time_s,
                )
                .map_err(|e| format!("recorder: {e}"))?;
            if let StepEvent::Ended { end, steps, .. } = &event {
                ended = Some((end.clone(), *steps));
            }
        }
        if self.study.is_some() {
            return self.study_report(report, event, leave_out);
        }
        if let Some((end, steps)) = ended {
            match end {
                EpisodeEnd::Success => {
                    self.status = format!("success held: demonstration saved ({steps} steps)");
                }
                EpisodeEnd::Rejected(why) => {
                    self.status = format!("attempt kept as rejected: {}", why.reason());
                    self.outcome = RecordingState::Discarded {
                        reason: why.reason().to_string(),
                    };
                }
            }
            // the next attempt starts from a new layout
            self.new_episode().map_err(|e| e.to_string())?;
        } else if report.reset_requested {
            self.apply(UiCommand::ResetEpisode);
        }
        if let Some(pedals) = input::pedals(self.session()) {
            let recording = self.recording();
            if let Some(command) = self.pedals.update(now, pedals, recording) {
                self.apply(command);
            }
        }
        Ok(())
    }

    fn recording(&self) -> bool {
        self.recorder
            .as_ref()
            .is_some_and(|r| r.state() != RecorderState::Idle)
    }

    fn key(&mut self, name: &str) {
        self.key_count += 1;
        if let Some(study) = &self.study
            && !matches!(study.walk.phase(), Phase::Ready | Phase::Running { .. })
        {
            // resting or done: the robot stays where it is
            return;
        }
        if let Some(keyboard) = &self.keyboard
            && let Some(key) = Key::from_name(name)
        {
            keyboard.press(key);
            self.keys.press(Instant::now());
        }
    }

    /// A new episode with the next seed (the recorder is idle).
    fn new_episode(&mut self) -> Result<(), SessionError> {
        let seed = self.env().seed() + 1;
        self.session_mut()
            .reset_episode(seed)
            .map_err(|e| SessionError::Input(e.to_string()))?;
        self.began_episode();
        Ok(())
    }

    fn began_episode(&mut self) {
        self.observed = false;
        self.success = false;
        self.success_streak = 0;
        self.episodes += 1;
        self.scene_version += 1;
        self.episode_start_gripper_m = position(&self.env().world_from_gripper());
    }

    /// Drops the attempt being recorded (kept under /rejected with the reason).
    fn discard(&mut self, reason: &str) {
        if let Some(recorder) = self.recorder.as_mut()
            && recorder.state() != RecorderState::Idle
        {
            let steps = recorder.steps();
            match recorder.discard(reason) {
                Ok(()) => {
                    self.outcome = RecordingState::Discarded {
                        reason: format!("{reason} ({steps} steps)"),
                    };
                }
                Err(error) => self.status = format!("discard: {error}"),
            }
        }
    }

    /// Closes the dataset (after the writes in flight).
    fn close_recorder(&mut self) {
        if let Some(mut recorder) = self.recorder.take() {
            let _ = recorder.discard("the dataset or task changed");
            let seen = recorder.reports().len();
            match recorder.finish() {
                Ok((reports, _)) => self.count_writes(reports.get(seen..).unwrap_or(&[])),
                Err(error) => self.status = format!("dataset: {error}"),
            }
        }
    }

    fn count_writes(&mut self, reports: &[crate::demo::WriteReport]) {
        for report in reports {
            if let Some(error) = &report.error {
                self.status = format!("a demonstration could not be written: {error}");
            } else if report.demo {
                self.demos_written += 1;
                self.outcome = RecordingState::Saved {
                    demo: report.name.clone(),
                    steps: report.steps as u64,
                };
            } else {
                self.attempts_rejected += 1;
            }
        }
    }

    fn open_recorder(&mut self) -> Result<(), String> {
        if self.recorder.is_some() {
            return Ok(());
        }
        let env = self.env();
        let cameras: Vec<String> = if self.options.images {
            DATASET_CAMERAS.iter().map(|c| c.to_string()).collect()
        } else {
            Vec::new()
        };
        let args = env_args(
            env.spec(),
            &self.env_config,
            &cameras,
            (DATASET_IMAGE_SIZE, DATASET_IMAGE_SIZE),
        );
        let mut config =
            RecorderConfig::for_env(env, &self.options.operator, &self.options.input.interface());
        if self.options.input.is_master() {
            config.motion_scale = Some(self.options.teleop.mapping.scale);
            config.input_columns = MASTER_STREAM_COLUMNS
                .iter()
                .map(|c| c.to_string())
                .collect();
        }
        let source: Option<Box<dyn crate::demo::ObservationSource>> = if self.options.images {
            let cams = crate::demo::cameras::EnvCameras::new(
                env,
                &DATASET_CAMERAS,
                DATASET_IMAGE_SIZE,
                DATASET_IMAGE_SIZE,
            )
            .map_err(|e| format!("camera observations: {e}"))?;
            Some(Box::new(cams))
        } else {
            None
        };
        let recorder = Recorder::new(
            &self.options.dataset,
            &args,
            WriterOptions::default(),
            config,
            source,
        )
        .map_err(|e| format!("{}: {e}", self.options.dataset.display()))?;
        self.recorder = Some(recorder);
        Ok(())
    }

    /// Replaces the env and/or the input: the session is rebuilt from what `make` returns
    /// (on failure `make` hands back what to go on with, and the reason).
    fn rebuild(
        &mut self,
        make: impl FnOnce(&Self, Env, OperatorInput) -> Rebuilt,
    ) -> Result<(), String> {
        #[allow(unused_mut)]
        let mut session = self.session.take().expect("session");
        #[cfg(any(feature = "ros1", feature = "ros2"))]
        let sim_node = session.take_sim_node();
        let (env, input) = session.into_parts();
        let rebuilt = make(self, env, input);
        if let Some((kind, keyboard)) = rebuilt.input_kind {
            self.options.input = kind;
            self.keyboard = keyboard;
        }
        match OperateSession::new(rebuilt.env, rebuilt.input, &self.operate_config) {
            #[allow(unused_mut)]
            Ok(mut session) => {
                // the SimulatorNode carries on publishing the new session
                #[cfg(any(feature = "ros1", feature = "ros2"))]
                if let Some(node) = sim_node {
                    session.attach_sim_node(node);
                }
                self.session = Some(session);
            }
            Err(e) => return Err(format!("cannot restart the session: {e}")),
        }
        self.start_master_trace();
        rebuilt.error.map_or(Ok(()), Err)
    }

    fn apply(&mut self, command: UiCommand) {
        if self.study.is_some() {
            self.study_command(command);
            return;
        }
        let result = match command {
            UiCommand::StudyContinue | UiCommand::StudyGiveUp => {
                Err("no study is running (ds4d gui --study FILE --operator ID)".into())
            }
            UiCommand::StartRecording => self.start_recording(),
            UiCommand::StopRecording => {
                self.discard("stopped by the operator before success");
                Ok(())
            }
            UiCommand::DiscardEpisode => {
                self.discard("discarded by the operator");
                Ok(())
            }
            UiCommand::ResetEpisode => {
                self.discard("reset by the operator");
                self.new_episode().map_err(|e| e.to_string()).map(|()| {
                    self.status = format!("new episode (layout seed {})", self.env().seed());
                })
            }
            UiCommand::SelectTask(task) => self.select_task(&task),
            UiCommand::SelectInput(name) => self.select_input(&name),
            UiCommand::SetDataset(path) => {
                self.discard("the dataset changed");
                self.close_recorder();
                self.status = format!("demonstrations go to {}", path.display());
                self.options.dataset = path;
                Ok(())
            }
            UiCommand::SelectCamera(_)
            | UiCommand::SetPointingCue(_)
            | UiCommand::ChooseDataset
            | UiCommand::Quit => Ok(()),
        };
        if let Err(error) = result {
            self.status = error;
        }
    }

    fn start_recording(&mut self) -> Result<(), String> {
        if self.recording() {
            return Ok(());
        }
        self.open_recorder()?;
        let recorder = self.recorder.as_mut().expect("opened above");
        recorder.start().map_err(|e| format!("cannot start: {e}"))?;
        // the step running now was not observed at its start: recording begins with the next
        self.observed = false;
        self.status = format!("recording {}", recorder.next_demo_name());
        Ok(())
    }

    fn select_task(&mut self, task: &str) -> Result<(), String> {
        let spec = load_task(task).map_err(|e| e.to_string())?;
        self.select_spec(spec, task)
    }

    fn select_spec(&mut self, spec: crate::tasks::TaskSpec, task: &str) -> Result<(), String> {
        self.discard("the task changed");
        self.close_recorder();
        let seed = self.options.seed;
        let config = self.env_config.clone();
        let mut loaded = false;
        self.rebuild(|_, old_env, input| match Env::new(spec, config, seed) {
            Ok(env) => {
                loaded = true;
                Rebuilt::new(env, input)
            }
            Err(e) => Rebuilt {
                error: Some(format!("task {task}: {e}")),
                ..Rebuilt::new(old_env, input)
            },
        })?;
        if loaded {
            self.options.task = task.to_string();
            self.began_episode();
            self.status = format!("task {}", self.env().spec().name);
        }
        Ok(())
    }

    fn select_input(&mut self, name: &str) -> Result<(), String> {
        self.open_input_kind(name, false)
    }

    /// Opens input `name`; again when it is already open and `force` (new sensitivities).
    fn open_input_kind(&mut self, name: &str, force: bool) -> Result<(), String> {
        let kind = InputKind::from_name(name).ok_or_else(|| format!("unknown input `{name}`"))?;
        if kind == self.options.input && !force {
            return Ok(());
        }
        self.discard("the input changed");
        // the dataset's interface and input-stream columns follow the input
        self.close_recorder();
        let old_kind = self.options.input;
        self.rebuild(|runner, env, old| {
            // the old device goes first: a backend may hold a port the new one needs
            drop(old);
            let open = |k| input::open_input(k, &runner.options.teleop, runner.options.sensitivity);
            let (kind, input, keyboard, error) = match open(kind) {
                Ok((input, keyboard)) => (kind, input, keyboard, None),
                Err(error) => {
                    let error = format!("cannot open {name}: {error}");
                    match open(old_kind) {
                        Ok((input, keyboard)) => (old_kind, input, keyboard, Some(error)),
                        // the keyboard always opens
                        Err(again) => {
                            let (input, keyboard) =
                                input::keyboard_input(runner.options.sensitivity);
                            (
                                InputKind::Keyboard,
                                input,
                                Some(keyboard),
                                Some(format!("{error}; {again}; the keyboard drives now")),
                            )
                        }
                    }
                }
            };
            Rebuilt {
                input_kind: Some((kind, keyboard)),
                error,
                ..Rebuilt::new(env, input)
            }
        })?;
        self.status = format!("input: {}", self.options.input.name());
        Ok(())
    }

    fn view(&mut self, now: Instant) -> OperatorView {
        let session = self.session.as_ref().expect("session");
        let url = session
            .teleop()
            .and_then(|t| t.device().pairing())
            .map(|p| p.url.as_str());
        if self.pairing.as_ref().map(|p| p.url.as_str()) != url {
            self.pairing = input::pairing_view(session).map(std::sync::Arc::new);
        }
        let env = session.env();
        let spec = env.spec();
        let (teleop, teleop_reason) = input::teleop_state(session);
        let health = input::health(
            self.options.input,
            session,
            &mut self.keys,
            self.last_control_step,
            now,
        );
        let rt = session.realtime();
        let recording = match &self.recorder {
            Some(r) if r.state() != RecorderState::Idle => RecordingState::Recording {
                demo: r.next_demo_name().to_string(),
                steps: r.steps() as u64,
            },
            _ => self.outcome.clone(),
        };
        OperatorView {
            task: spec.name.clone(),
            goal: spec.description.clone(),
            tasks: tasks::builtin_tasks()
                .iter()
                .map(|t| t.name.to_string())
                .collect(),
            teleop,
            teleop_reason,
            input_kind: self.options.input.name().into(),
            inputs: InputKind::ALL
                .iter()
                .map(|k| k.name().to_string())
                .collect(),
            input: Some(health),
            force_feedback: input::force_bar(session),
            operator: self.options.operator.clone(),
            scale: self.options.teleop.mapping.scale,
            episode_time_s: env.steps() as f64 / CONTROL_RATE_HZ,
            success: self.success,
            success_hold: (self.success_streak, spec.success_hold_steps),
            recording,
            demos: self.demos_written,
            dataset: self.options.dataset.display().to_string(),
            realtime: RealTime {
                ratio: rt.realtime_factor,
                behind_s: rt.behind_substeps as f64 * SUBSTEP.as_secs_f64(),
                dropped_steps: rt
                    .dropped_substeps
                    .div_ceil(SUBSTEPS_PER_CONTROL_STEP as u64),
            },
            status: self.status.clone(),
            study: self.study.as_ref().map(StudyRun::view),
            pairing: self.pairing.clone(),
            ..OperatorView::new(&spec.name)
        }
    }

    fn summary(&self) -> SessionSummary {
        let rt = self.session().realtime();
        SessionSummary {
            task: self.env().spec().name.clone(),
            input: self.options.input.name().into(),
            control_steps: self.control_steps,
            episodes: self.episodes,
            episode_start_gripper_m: self.episode_start_gripper_m,
            gripper_m: position(&self.env().world_from_gripper()),
            keys: self.key_count,
            dropped_substeps: rt.dropped_substeps,
            late_substeps: rt.late_substeps,
            realtime_factor: rt.realtime_factor,
            demos_written: self.demos_written,
            attempts_rejected: self.attempts_rejected,
            dataset: PathBuf::from(&self.options.dataset).display().to_string(),
            study: self.study.as_ref().map(StudyRun::summary),
        }
    }

    fn publish(&mut self, shared: &Arc<Mutex<Published>>, now: Instant) {
        if let Some(recorder) = self.recorder.as_mut() {
            let reports = recorder.poll_writes();
            self.count_writes(&reports);
        }
        let view = self.view(now);
        let summary = self.summary();
        let env = self.env();
        let spec = env.spec();
        let scene = env.scene();
        let mut published = shared.lock().unwrap_or_else(|e| e.into_inner());
        published.robot_q.clear();
        published.robot_q.extend_from_slice(env.world().robot_q());
        published.task_bodies.clear();
        for index in 0..spec.bodies.len() {
            use crate::tasks::TaskScene;
            published
                .task_bodies
                .push(scene.world_from_body(BodyId(index)));
        }
        if published.scene_version != self.scene_version {
            published.spec = spec.clone();
            published.layout = env.layout().clone();
            published.scene_version = self.scene_version;
        }
        published.view = view;
        published.summary = summary;
    }

    /// What the window needs before the first publish.
    pub(super) fn initial(&mut self) -> Published {
        let env = self.env();
        Published {
            scene_version: self.scene_version,
            spec: env.spec().clone(),
            layout: env.layout().clone(),
            robot_q: env.world().robot_q().to_vec(),
            task_bodies: Vec::new(),
            view: self.view(Instant::now()),
            summary: self.summary(),
            pairing: self
                .session
                .as_ref()
                .and_then(|s| s.teleop())
                .and_then(|t| t.device().pairing())
                .cloned(),
            stopped: None,
        }
    }
}

/// The study walk-through (`ds4d gui --study`): each trial set up, recorded from the first
/// motion, its series gathered, its row written when it ends.
impl Runner {
    fn study_command(&mut self, command: UiCommand) {
        let Some(study) = self.study.as_mut() else {
            return;
        };
        match command {
            UiCommand::StudyContinue => {
                if study.walk.continue_key() {
                    self.study_setup();
                }
            }
            UiCommand::StudyGiveUp => {
                if let Some(end) = study.walk.give_up_key() {
                    self.study_end_trial(end);
                }
            }
            UiCommand::SelectCamera(_)
            | UiCommand::SetPointingCue(_)
            | UiCommand::ChooseDataset
            | UiCommand::Quit => {}
            _ => {
                self.status =
                    "a study is running: its trials choose the task, input and dataset".into()
            }
        }
    }

    /// Sets up the trial the walk-through is ready for: its interface's input (with its
    /// sensitivities), its task, its layout seed, a recorder armed for the first motion.
    fn study_setup(&mut self) {
        let Some(planned) = self
            .study
            .as_ref()
            .and_then(|s| s.walk.needs_setup())
            .cloned()
        else {
            return;
        };
        if let Err(error) = self.study_try_setup(&planned) {
            self.status = format!("cannot set the trial up: {error} (G gives it up)");
        }
    }

    fn study_try_setup(
        &mut self,
        planned: &crate::study::config::PlannedTrial,
    ) -> Result<(), String> {
        let study = self.study.as_ref().expect("study");
        let config = &study.options.config;
        let interface = config
            .interface(&planned.interface)
            .ok_or("unknown interface")?
            .clone();
        let task_entry = config.task(&planned.task).ok_or("unknown task")?.clone();
        let spec = crate::study::simulate::load_task(&planned.task, &study.options.study_dir)?;
        self.close_recorder();
        // the trial's device, opened afresh (its sensitivities may differ from the last)
        let study_dir = self
            .study
            .as_ref()
            .expect("study")
            .options
            .study_dir
            .clone();
        let (kind, teleop) = app_study::interface_input(&interface, &study_dir)?;
        self.options.sensitivity = crate::teleop::delta::Sensitivity {
            position: interface.position_sensitivity(),
            rotation: interface.rotation_sensitivity(),
        };
        if let Some(teleop) = teleop {
            self.options.teleop = teleop;
        }
        self.open_input_kind(kind.name(), true)?;
        if self.options.input != kind {
            return Err(format!("the {} did not open", kind.name()));
        }
        if self.env().spec().name != spec.name {
            let name = spec.name.clone();
            self.select_spec(spec, &planned.task)?;
            if self.env().spec().name != name {
                return Err(format!("task {name} did not load"));
            }
        }
        self.session_mut()
            .reset_episode(planned.layout_seed)
            .map_err(|e| e.to_string())?;
        self.began_episode();
        let study = self.study.as_ref().expect("study");
        self.options.dataset = study.dataset_path(&self.env().spec().name);
        self.open_recorder()?;
        let recorder = self.recorder.as_mut().expect("opened above");
        recorder.set_hold_ended(true);
        // recording (and the trial) begins with the first step whose input moves: for a
        // master, its own samples say so (its goal turns while the gripper aligns)
        let armed = if kind.is_master() {
            recorder.arm_on_input_motion()
        } else {
            recorder.arm(0.0)
        };
        armed.map_err(|e| format!("cannot start: {e}"))?;
        self.observed = false;
        let series = crate::study::trial::SeriesRecorder::new(self.env(), task_entry.targets());
        // a master trial's clock starts with the next step (again at each step until it moves)
        let start_s = self.next_step_start_s();
        let master_origin_s = self.master_stream.as_mut().map(|stream| {
            stream.restart();
            start_s
        });
        let study = self.study.as_mut().expect("study");
        study.series = Some(series);
        study.master_origin_s = master_origin_s;
        let (k, n) = study.walk.position();
        self.status = app_study::trial_line(k, n, planned);
        Ok(())
    }

    /// A control step during the walk-through.
    /// `left_out`: an idle step of the trial kept out of its demonstration (the recorder did not
    /// see it); the trial's metrics and clock count it all the same.
    fn study_report(
        &mut self,
        report: &ControlStepReport,
        event: StepEvent,
        left_out: bool,
    ) -> Result<(), String> {
        let next_step_start_s = self.next_step_start_s();
        let session = self.session.as_ref().expect("session");
        let env = session.env();
        let Some(study) = self.study.as_mut() else {
            return Ok(());
        };
        let recorded =
            left_out || matches!(event, StepEvent::Recorded { .. } | StepEvent::Ended { .. });
        let end = match (&event, study.walk.phase()) {
            (StepEvent::NotRecording, Phase::Ready) if !left_out => {
                // the series starts from the step in which the input first moves
                if let Some(series) = study.series.as_mut() {
                    let targets = series_targets(&study.options.config, study.walk.current());
                    *series = crate::study::trial::SeriesRecorder::new(env, targets);
                }
                if let (Some(origin_s), Some(stream)) =
                    (study.master_origin_s.as_mut(), self.master_stream.as_mut())
                {
                    *origin_s = next_step_start_s;
                    stream.restart();
                }
                None
            }
            (_, Phase::Ready | Phase::Running { .. }) if recorded => {
                study.walk.first_motion();
                if let Some(series) = study.series.as_mut() {
                    series.push(report, env);
                }
                match &event {
                    StepEvent::Ended {
                        end: crate::demo::EpisodeEnd::Success,
                        ..
                    } => study.walk.step(true),
                    StepEvent::Ended {
                        end: crate::demo::EpisodeEnd::Rejected(why),
                        ..
                    } => {
                        study.walk.step(false);
                        Some(TrialEnd::GiveUp(why.reason().to_string()))
                    }
                    _ => study.walk.step(false),
                }
            }
            _ => None,
        };
        if let Some(end) = end {
            self.study_end_trial(end);
        }
        Ok(())
    }

    /// Ends the current trial: its metrics from the series, its row into trials.csv and onto
    /// the demonstration, then the next trial (or a rest, or done).
    fn study_end_trial(&mut self, end: TrialEnd) {
        if let TrialEnd::GiveUp(reason) = &end {
            // a recording in progress (or an armed recorder) becomes the rejected attempt
            self.discard(reason);
        }
        let task_name = self.env().spec().name.clone();
        let Some(study) = self.study.as_mut() else {
            return;
        };
        let Some(planned) = study.walk.current().cloned() else {
            return;
        };
        let master = study
            .master_origin_s
            .take()
            .zip(self.master_stream.as_mut())
            .map(|(origin_s, stream)| stream.take_record(origin_s));
        let series = study
            .series
            .take()
            .map(|s| s.finish(master))
            .unwrap_or_default();
        let metrics = series.metrics();
        let mut row = crate::study::trial::trial_row(
            &study.options.config,
            &planned,
            app_study::OPERATOR_KIND,
            &task_name,
            metrics,
            series.steps(),
        );
        let file = app_study::dataset_file(&task_name);
        let mut result = Ok(());
        if let Some(recorder) = self.recorder.as_mut()
            && let Some((demo, _)) = recorder.held()
        {
            row.demonstration = if demo {
                format!("{file}:/data/{}", recorder.next_demo_name())
            } else {
                match next_rejected_name(recorder.path()) {
                    Ok(name) => format!("{file}:/rejected/{name}"),
                    Err(e) => {
                        result = Err(e);
                        String::new()
                    }
                }
            };
            let mut value = serde_json::to_value(&row).unwrap_or_default();
            if let Some(fields) = value.as_object_mut() {
                fields.insert(
                    "idle_steps_left_out".into(),
                    std::mem::take(&mut self.idle_steps_left_out).into(),
                );
            }
            if let Err(e) = recorder.release_held(|episode| episode.meta.study_trial = Some(value))
            {
                result = Err(e.to_string());
            }
        }
        let (k, n) = study.walk.position();
        let outcome = row.outcome.clone();
        let time = row
            .metrics
            .completion_time_s
            .map(|t| format!(" in {t:.2} s"))
            .unwrap_or_default();
        if let Err(e) = study.add_row(row) {
            result = Err(e);
        }
        study.walk.trial_finished();
        let done = *study.walk.phase() == Phase::Done;
        self.status = match (&end, result) {
            (_, Err(e)) => format!("trial {k} of {n}: {e}"),
            (TrialEnd::Success, Ok(())) => format!("trial {k} of {n}: {outcome}{time}"),
            (TrialEnd::GiveUp(reason), Ok(())) => format!("trial {k} of {n}: {outcome} ({reason})"),
        };
        if done {
            // every write durable before the operator goes
            self.close_recorder();
        } else {
            self.study_setup();
        }
    }
}

fn series_targets(
    config: &crate::study::StudyConfig,
    planned: Option<&crate::study::PlannedTrial>,
) -> Vec<String> {
    planned
        .and_then(|p| config.task(&p.task))
        .map(|t| t.targets())
        .unwrap_or_default()
}

/// The name the dataset's next rejected attempt gets (the file is closed between writes, and
/// the recorder's earlier writes are durable: the one before this was waited for at `arm`).
fn next_rejected_name(path: &std::path::Path) -> Result<String, String> {
    let writer = crate::record::DatasetWriter::open_or_create(path, &serde_json::json!({}))
        .map_err(|e| format!("{}: {e}", path.display()))?;
    Ok(writer.next_rejected_name())
}

//! The overlay: a status panel (task and goal, teleop state, input health, timer, success,
//! recording and demo count, operator, scale, real-time shortfall) and a control panel (task,
//! input and camera pickers, pointing cue, start/stop/discard, reset, dataset file) with
//! keyboard shortcuts. It reads an `OperatorView` and appends `UiCommand`s; it changes nothing
//! else. The shortcuts avoid robosuite's keyboard map (arrows . ; e r y h o p space q), which the
//! window hands to the keyboard device instead.

use egui::{Align2, Color32, Key, RichText};

use super::{OperatorView, RecordingState, TeleopState, UiCommand};

/// The keyboard shortcuts, as shown in the control panel.
pub const KEY_BINDINGS: [(&str, &str); 9] = [
    ("Enter", "start/stop demonstration"),
    ("Backspace", "discard demonstration"),
    ("N", "new episode (reset)"),
    ("T", "next task"),
    ("I", "next input"),
    ("1-9", "camera"),
    ("C", "pointing cue on/off"),
    ("D", "choose dataset file"),
    ("Esc", "quit"),
];

/// The shortcuts while a study is walked through (the task, input, dataset and recording are
/// the study's, so their shortcuts are off).
pub const STUDY_KEY_BINDINGS: [(&str, &str); 5] = [
    ("Enter", "continue after a rest"),
    ("G", "give the trial up"),
    ("1-9", "camera"),
    ("C", "pointing cue on/off"),
    ("Esc", "quit"),
];

/// robosuite's keyboard map, shown while the keyboard drives the robot.
pub const KEYBOARD_DEVICE_HELP: &str = "arrows: x/y   ; .: up/down   e r / y h / o p: rotate   \
space: open/close gripper   q: reset";

const OK: Color32 = Color32::from_rgb(80, 200, 120);
const WARN: Color32 = Color32::from_rgb(240, 180, 40);
const BAD: Color32 = Color32::from_rgb(240, 80, 70);
const CLUTCH: Color32 = Color32::from_rgb(110, 160, 255);
const MUTED: Color32 = Color32::from_rgb(160, 160, 160);

/// The colour of each teleop state.
pub fn teleop_colour(state: TeleopState) -> Color32 {
    match state {
        TeleopState::Following => OK,
        TeleopState::WaitingForAlignment => WARN,
        TeleopState::Clutched => CLUTCH,
        TeleopState::OperatorAbsent => Color32::from_rgb(230, 130, 50),
        TeleopState::InputStale => BAD,
        TeleopState::NoInput => MUTED,
    }
}

fn format_time(seconds: f64) -> String {
    let seconds = seconds.max(0.0);
    let minutes = (seconds / 60.0).floor();
    format!("{:02}:{:04.1}", minutes as u64, seconds - 60.0 * minutes)
}

fn recording_command(recording: &RecordingState) -> UiCommand {
    match recording {
        RecordingState::Recording { .. } => UiCommand::StopRecording,
        _ => UiCommand::StartRecording,
    }
}

/// The choice after `current` in `choices` (wrapping), if there is another.
fn next_choice(choices: &[String], current: &str) -> Option<String> {
    if choices.len() < 2 {
        return None;
    }
    let index = choices
        .iter()
        .position(|c| c == current)
        .map_or(0, |i| i + 1);
    Some(choices[index % choices.len()].clone())
}

fn input_line(view: &OperatorView) -> (Color32, String) {
    match &view.input {
        Some(input) => {
            let age = input
                .last_message_age_s
                .map_or("none yet".to_string(), |a| {
                    if a < 10.0 {
                        format!("{:.0} ms ago", 1e3 * a)
                    } else {
                        format!("{a:.0} s ago")
                    }
                });
            let latency = input
                .latency_s
                .map_or(String::new(), |l| format!(", latency {:.1} ms", 1e3 * l));
            (
                if input.ok { OK } else { BAD },
                format!(
                    "input: {} {:.0} Hz, last {age}{latency}",
                    input.device, input.rate_hz
                ),
            )
        }
        None => (MUTED, "input: none".to_string()),
    }
}

/// Draws the overlay for one frame and appends what the operator asked for to `commands`.
fn force_bar_text(bar: &super::ForceBar) -> String {
    if bar.active {
        format!(
            "force feedback {:.2} N (max {:.1})",
            bar.force_n, bar.max_force_n
        )
    } else {
        "force feedback: zero (not following)".to_string()
    }
}

pub fn draw_overlay(ctx: &egui::Context, view: &OperatorView, commands: &mut Vec<UiCommand>) {
    // keyboard shortcuts, unless a text field is being typed into
    if !ctx.egui_wants_keyboard_input() {
        ctx.input(|input| shortcuts(input, view, commands));
    }

    egui::Window::new("status")
        .title_bar(false)
        .resizable(false)
        .movable(false)
        .anchor(Align2::LEFT_TOP, [8.0, 8.0])
        .show(ctx, |ui| {
            ui.label(RichText::new(format!("task: {}", view.task)).strong());
            if !view.goal.is_empty() {
                ui.label(format!("goal: {}", view.goal));
            }
            ui.colored_label(
                teleop_colour(view.teleop),
                RichText::new(format!("teleop: {}", view.teleop.label())).strong(),
            );
            if !view.teleop_reason.is_empty() {
                ui.small(&view.teleop_reason);
            }
            let (colour, line) = input_line(view);
            ui.colored_label(colour, line);
            if let Some(input) = &view.input
                && !input.detail.is_empty()
            {
                ui.small(&input.detail);
            }
            if let Some(pairing) = &view.pairing {
                let connected = view.input.as_ref().is_some_and(|i| i.ok);
                pairing_panel(ui, pairing, !connected);
            }
            if let Some(bar) = &view.force_feedback {
                ui.add(
                    egui::ProgressBar::new((bar.force_n / bar.max_force_n.max(1e-9)) as f32)
                        .desired_width(200.0)
                        .text(force_bar_text(bar)),
                );
            }
            ui.label(format!(
                "operator: {}   scale: {:.2}",
                if view.operator.is_empty() {
                    "(unnamed)"
                } else {
                    &view.operator
                },
                view.scale
            ));
            ui.label(format!("time: {}", format_time(view.episode_time_s)));
            let (held, needed) = view.success_hold;
            if view.success {
                ui.colored_label(OK, format!("success (held {held}/{needed})"));
            } else {
                ui.label(format!("success: not yet ({held}/{needed})"));
            }
            match &view.recording {
                RecordingState::Off => ui.label("recording: off"),
                RecordingState::Recording { demo, steps } => {
                    ui.colored_label(BAD, format!("REC {demo}, {steps} steps"))
                }
                RecordingState::Saved { demo, steps } => {
                    ui.colored_label(OK, format!("saved {demo} ({steps} steps)"))
                }
                RecordingState::Discarded { reason } => {
                    ui.colored_label(WARN, format!("discarded: {reason}"))
                }
            };
            ui.label(format!("demos: {}", view.demos));
            let rt = view.realtime;
            let line = format!("sim: {:.2}x real time", rt.ratio);
            if rt.short() {
                ui.colored_label(BAD, line);
            } else {
                ui.label(line);
            }
            if !view.status.is_empty() {
                ui.separator();
                ui.label(&view.status);
            }
        });

    if let Some(study) = &view.study {
        study_panel(ctx, study);
    }

    if view.realtime.short() {
        let rt = view.realtime;
        egui::Area::new(egui::Id::unique("shortfall"))
            .anchor(Align2::CENTER_TOP, [0.0, 8.0])
            .show(ctx, |ui| {
                egui::Frame::new()
                    .fill(Color32::from_black_alpha(200))
                    .inner_margin(6.0)
                    .show(ui, |ui| {
                        ui.colored_label(
                            BAD,
                            RichText::new(format!(
                                "SIMULATION BEHIND REAL TIME: {:.2}x, {:.0} ms behind, {} steps dropped",
                                rt.ratio,
                                1e3 * rt.behind_s,
                                rt.dropped_steps
                            ))
                            .strong(),
                        );
                    });
            });
    }

    egui::Window::new("controls")
        .title_bar(false)
        .resizable(false)
        .movable(false)
        .anchor(Align2::LEFT_BOTTOM, [8.0, -8.0])
        .show(ctx, |ui| {
            if view.study.is_some() {
                study_controls(ui, view, commands)
            } else {
                controls(ui, view, commands)
            }
        });
}

/// The study's panel: the trial, what to do, and during a rest break its countdown.
/// The web input's URL (selectable text) and its QR code, open while no device drives.
fn pairing_panel(ui: &mut egui::Ui, pairing: &super::PairingView, open: bool) {
    egui::CollapsingHeader::new(format!("pair a {}", pairing.device))
        .id_salt("pairing")
        .default_open(open)
        .show(ui, |ui| {
            ui.small("open this URL in its browser (the token changes at every start):");
            let mut url = pairing.url.as_str();
            ui.add(egui::TextEdit::singleline(&mut url).desired_width(260.0));
            if let Some(sha) = &pairing.certificate_sha256 {
                ui.small(format!(
                    "self-signed certificate: the browser warns once; its SHA-256 is {sha}"
                ));
            }
            if pairing.qr_width > 0 {
                let quiet = 2usize;
                let cells = pairing.qr_width + 2 * quiet;
                let module = (200.0 / cells as f32).floor().max(2.0);
                let side = module * cells as f32;
                let (rect, _) =
                    ui.allocate_exact_size(egui::vec2(side, side), egui::Sense::hover());
                let painter = ui.painter_at(rect);
                painter.rect_filled(rect, 0.0, egui::Color32::WHITE);
                for row in 0..pairing.qr_width {
                    for column in 0..pairing.qr_width {
                        if pairing.qr_modules[row * pairing.qr_width + column] {
                            let min = rect.min
                                + egui::vec2(
                                    (column + quiet) as f32 * module,
                                    (row + quiet) as f32 * module,
                                );
                            painter.rect_filled(
                                egui::Rect::from_min_size(min, egui::vec2(module, module)),
                                0.0,
                                egui::Color32::BLACK,
                            );
                        }
                    }
                }
            }
        });
}

fn study_panel(ctx: &egui::Context, study: &super::StudyView) {
    egui::Window::new("study")
        .title_bar(false)
        .resizable(false)
        .movable(false)
        .anchor(Align2::RIGHT_TOP, [-8.0, 8.0])
        .show(ctx, |ui| {
            ui.label(RichText::new(format!("study {}", study.study)).strong());
            ui.label(RichText::new(&study.trial_line).strong().size(18.0));
            if let Some(remaining) = study.rest_remaining_s {
                ui.colored_label(
                    CLUTCH,
                    RichText::new(format!("REST {}", format_time(remaining.ceil())))
                        .strong()
                        .size(28.0),
                );
            }
            let colour = match study.phase.as_str() {
                "running" => OK,
                "ready" => WARN,
                _ => MUTED,
            };
            ui.colored_label(colour, &study.instruction);
            ui.small(format!(
                "{} of {} trials done",
                study.trials_done, study.trials
            ));
        });
}

fn study_controls(ui: &mut egui::Ui, view: &OperatorView, commands: &mut Vec<UiCommand>) {
    ui.horizontal(|ui| {
        ui.label("camera:");
        for camera in &view.cameras {
            if ui
                .selectable_label(*camera == view.camera, camera)
                .clicked()
                && *camera != view.camera
            {
                commands.push(UiCommand::SelectCamera(camera.clone()));
            }
        }
        let mut cue = view.pointing_cue;
        if ui.checkbox(&mut cue, "pointing cue").changed() {
            commands.push(UiCommand::SetPointingCue(cue));
        }
        if ui.button("continue").clicked() {
            commands.push(UiCommand::StudyContinue);
        }
        if ui.button("give up").clicked() {
            commands.push(UiCommand::StudyGiveUp);
        }
        if ui.button("quit").clicked() {
            commands.push(UiCommand::Quit);
        }
    });
    if view.input_kind == "keyboard" {
        ui.small(KEYBOARD_DEVICE_HELP);
    }
    let keys: Vec<String> = STUDY_KEY_BINDINGS
        .iter()
        .map(|(key, what)| format!("{key}: {what}"))
        .collect();
    ui.small(keys.join("   "));
}

fn shortcuts(input: &egui::InputState, view: &OperatorView, commands: &mut Vec<UiCommand>) {
    if input.key_pressed(Key::C) {
        commands.push(UiCommand::SetPointingCue(!view.pointing_cue));
    }
    let digits = [
        Key::Num1,
        Key::Num2,
        Key::Num3,
        Key::Num4,
        Key::Num5,
        Key::Num6,
        Key::Num7,
        Key::Num8,
        Key::Num9,
    ];
    for (key, camera) in digits.iter().zip(&view.cameras) {
        if input.key_pressed(*key) && *camera != view.camera {
            commands.push(UiCommand::SelectCamera(camera.clone()));
        }
    }
    if input.key_pressed(Key::Escape) && view.study.is_some() {
        commands.push(UiCommand::Quit);
    }
    if view.study.is_some() {
        // the study owns the task, input, dataset and recording
        if input.key_pressed(Key::Enter) {
            commands.push(UiCommand::StudyContinue);
        }
        if input.key_pressed(Key::G) {
            commands.push(UiCommand::StudyGiveUp);
        }
        return;
    }
    if input.key_pressed(Key::Enter) {
        commands.push(recording_command(&view.recording));
    }
    if input.key_pressed(Key::Backspace) {
        commands.push(UiCommand::DiscardEpisode);
    }
    if input.key_pressed(Key::N) {
        commands.push(UiCommand::ResetEpisode);
    }
    if input.key_pressed(Key::T)
        && let Some(task) = next_choice(&view.tasks, &view.task)
    {
        commands.push(UiCommand::SelectTask(task));
    }
    if input.key_pressed(Key::I)
        && let Some(kind) = next_choice(&view.inputs, &view.input_kind)
    {
        commands.push(UiCommand::SelectInput(kind));
    }
    if input.key_pressed(Key::D) {
        commands.push(UiCommand::ChooseDataset);
    }
    if input.key_pressed(Key::Escape) {
        commands.push(UiCommand::Quit);
    }
}

fn controls(ui: &mut egui::Ui, view: &OperatorView, commands: &mut Vec<UiCommand>) {
    ui.horizontal(|ui| {
        ui.label("task:");
        let mut task = view.task.clone();
        egui::ComboBox::from_id_salt("task")
            .selected_text(&view.task)
            .show_ui(ui, |ui| {
                for name in &view.tasks {
                    ui.selectable_value(&mut task, name.clone(), name);
                }
            });
        if task != view.task {
            commands.push(UiCommand::SelectTask(task));
        }
        ui.label("input:");
        let mut kind = view.input_kind.clone();
        egui::ComboBox::from_id_salt("input")
            .selected_text(&view.input_kind)
            .show_ui(ui, |ui| {
                for name in &view.inputs {
                    ui.selectable_value(&mut kind, name.clone(), name);
                }
            });
        if kind != view.input_kind {
            commands.push(UiCommand::SelectInput(kind));
        }
        ui.label("camera:");
        for camera in &view.cameras {
            if ui
                .selectable_label(*camera == view.camera, camera)
                .clicked()
                && *camera != view.camera
            {
                commands.push(UiCommand::SelectCamera(camera.clone()));
            }
        }
    });
    ui.horizontal(|ui| {
        let mut cue = view.pointing_cue;
        if ui.checkbox(&mut cue, "pointing cue").changed() {
            commands.push(UiCommand::SetPointingCue(cue));
        }
        let record = match view.recording {
            RecordingState::Recording { .. } => "stop demonstration",
            _ => "start demonstration",
        };
        if ui.button(record).clicked() {
            commands.push(recording_command(&view.recording));
        }
        if ui.button("discard").clicked() {
            commands.push(UiCommand::DiscardEpisode);
        }
        if ui.button("reset").clicked() {
            commands.push(UiCommand::ResetEpisode);
        }
        if ui.button("quit").clicked() {
            commands.push(UiCommand::Quit);
        }
    });
    ui.horizontal(|ui| {
        ui.label("dataset:");
        // the typed path: kept in egui's memory while edited, taken on Enter or leaving the field
        let id = egui::Id::unique("dataset path");
        let mut text = ui
            .data(|d| d.get_temp::<String>(id))
            .unwrap_or_else(|| view.dataset.clone());
        let response = ui.add(egui::TextEdit::singleline(&mut text).desired_width(360.0));
        if response.lost_focus() {
            let typed = text.trim();
            if !typed.is_empty() && typed != view.dataset {
                commands.push(UiCommand::SetDataset(typed.into()));
            }
            ui.data_mut(|d| d.remove::<String>(id));
        } else if response.has_focus() {
            ui.data_mut(|d| d.insert_temp(id, text));
        }
        if ui.button("choose...").clicked() {
            commands.push(UiCommand::ChooseDataset);
        }
    });
    if view.input_kind == "keyboard" {
        ui.small(KEYBOARD_DEVICE_HELP);
    }
    let keys: Vec<String> = KEY_BINDINGS
        .iter()
        .map(|(key, what)| format!("{key}: {what}"))
        .collect();
    ui.small(keys.join("   "));
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::ui::{InputHealth, RealTime};

    fn view() -> OperatorView {
        OperatorView {
            goal: "lift the cube".into(),
            tasks: vec!["lift".into(), "stack".into()],
            teleop: TeleopState::Following,
            input_kind: "udp".into(),
            inputs: vec!["keyboard".into(), "udp".into()],
            input: Some(InputHealth {
                device: "udp".into(),
                rate_hz: 998.0,
                last_message_age_s: Some(0.002),
                latency_s: Some(0.0004),
                ok: true,
                detail: String::new(),
            }),
            force_feedback: Some(crate::ui::ForceBar {
                force_n: 1.25,
                max_force_n: 3.0,
                active: true,
            }),
            operator: "ana".into(),
            scale: 0.5,
            episode_time_s: 83.3,
            success_hold: (3, 10),
            recording: RecordingState::Recording {
                demo: "demo_4".into(),
                steps: 120,
            },
            demos: 4,
            dataset: "/tmp/demos.hdf5".into(),
            cameras: vec!["agentview".into(), "frontview".into()],
            camera: "agentview".into(),
            pointing_cue: true,
            ..OperatorView::new("lift")
        }
    }

    fn frame(
        ctx: &egui::Context,
        view: &OperatorView,
        events: Vec<egui::Event>,
    ) -> (Vec<UiCommand>, Vec<String>) {
        let mut commands = Vec::new();
        let input = egui::RawInput {
            screen_rect: Some(egui::Rect::from_min_size(
                egui::Pos2::ZERO,
                egui::vec2(1280.0, 720.0),
            )),
            events,
            ..Default::default()
        };
        let output = ctx.run_pass(input, |ctx| draw_overlay(ctx, view, &mut commands));
        let texts = output
            .shapes
            .iter()
            .filter_map(|clipped| match &clipped.shape {
                egui::Shape::Text(text) => Some(text.galley.text().to_string()),
                _ => None,
            })
            .collect();
        (commands, texts)
    }

    fn key(key: Key) -> egui::Event {
        egui::Event::Key {
            key,
            physical_key: None,
            pressed: true,
            repeat: false,
            modifiers: Default::default(),
        }
    }

    fn shows(texts: &[String], expected: &str) {
        assert!(
            texts.iter().any(|t| t == expected),
            "{expected:?} not in {texts:?}"
        );
    }

    #[test]
    fn overlay_shows_the_session_and_emits_nothing_unasked() {
        let ctx = egui::Context::default();
        let view = view();
        // the first pass lays the windows out; the second draws them in place
        frame(&ctx, &view, Vec::new());
        let (commands, texts) = frame(&ctx, &view, Vec::new());
        assert!(commands.is_empty(), "{commands:?}");
        for expected in [
            "task: lift",
            "goal: lift the cube",
            "teleop: following",
            "input: udp 998 Hz, last 2 ms ago, latency 0.4 ms",
            "force feedback 1.25 N (max 3.0)",
            "operator: ana   scale: 0.50",
            "time: 01:23.3",
            "success: not yet (3/10)",
            "REC demo_4, 120 steps",
            "demos: 4",
            "sim: 1.00x real time",
            "stop demonstration",
        ] {
            shows(&texts, expected);
        }
        assert!(!texts.iter().any(|t| t.starts_with("SIMULATION BEHIND")));
        // the keyboard's own map is shown only while the keyboard drives
        assert!(!texts.iter().any(|t| t.starts_with("arrows: x/y")));
    }

    #[test]
    fn shortfall_and_states_are_shown() {
        let ctx = egui::Context::default();
        let view = OperatorView {
            teleop: TeleopState::InputStale,
            input_kind: "keyboard".into(),
            realtime: RealTime {
                ratio: 0.61,
                behind_s: 0.25,
                dropped_steps: 3,
            },
            recording: RecordingState::Off,
            ..view()
        };
        frame(&ctx, &view, Vec::new());
        let (_, texts) = frame(&ctx, &view, Vec::new());
        shows(&texts, "teleop: input stale");
        shows(
            &texts,
            "SIMULATION BEHIND REAL TIME: 0.61x, 250 ms behind, 3 steps dropped",
        );
        shows(&texts, "start demonstration");
        assert!(texts.iter().any(|t| t.starts_with("arrows: x/y")));
        // each state has its own colour
        let states = [
            TeleopState::NoInput,
            TeleopState::InputStale,
            TeleopState::OperatorAbsent,
            TeleopState::Clutched,
            TeleopState::WaitingForAlignment,
            TeleopState::Following,
        ];
        for (i, a) in states.iter().enumerate() {
            for b in &states[i + 1..] {
                assert_ne!(teleop_colour(*a), teleop_colour(*b), "{a:?} {b:?}");
            }
        }
    }

    #[test]
    fn keys_become_commands_and_leave_the_keyboard_map_alone() {
        let ctx = egui::Context::default();
        let view = view();
        frame(&ctx, &view, Vec::new());
        let (commands, _) = frame(
            &ctx,
            &view,
            vec![
                key(Key::C),
                key(Key::Num2),
                key(Key::Num1),
                key(Key::Enter),
                key(Key::T),
                key(Key::I),
                key(Key::N),
                key(Key::Backspace),
                key(Key::D),
                key(Key::Escape),
            ],
        );
        assert_eq!(
            commands,
            [
                UiCommand::SetPointingCue(false),
                UiCommand::SelectCamera("frontview".into()),
                UiCommand::StopRecording,
                UiCommand::DiscardEpisode,
                UiCommand::ResetEpisode,
                UiCommand::SelectTask("stack".into()),
                UiCommand::SelectInput("keyboard".into()),
                UiCommand::ChooseDataset,
                UiCommand::Quit,
            ]
        );
        assert!(commands[0].is_view_command() && commands[1].is_view_command());
        assert!(!commands[2].is_view_command());
        // robosuite's keys drive the robot, not the overlay
        let robot_keys = [
            Key::ArrowUp,
            Key::ArrowDown,
            Key::ArrowLeft,
            Key::ArrowRight,
            Key::Period,
            Key::Semicolon,
            Key::E,
            Key::R,
            Key::Y,
            Key::H,
            Key::O,
            Key::P,
            Key::Space,
            Key::Q,
        ];
        let (commands, _) = frame(&ctx, &view, robot_keys.map(key).to_vec());
        assert!(commands.is_empty(), "{commands:?}");
        // not recording: Enter starts a demonstration
        let idle = OperatorView {
            recording: RecordingState::Off,
            ..view
        };
        let (commands, _) = frame(&ctx, &idle, vec![key(Key::Enter)]);
        assert_eq!(commands, [UiCommand::StartRecording]);
    }

    #[test]
    fn a_study_shows_the_trial_and_the_rest_countdown_and_takes_its_keys() {
        let ctx = egui::Context::default();
        let view = OperatorView {
            study: Some(crate::ui::StudyView {
                study: "tiny".into(),
                trial_line: "trial 2 of 6: interface keys, task lift, trial 2".into(),
                phase: "rest".into(),
                instruction: "rest break: press Enter to continue".into(),
                rest_remaining_s: Some(41.3),
                trials_done: 1,
                trials: 6,
            }),
            recording: RecordingState::Off,
            ..view()
        };
        frame(&ctx, &view, Vec::new());
        let (commands, texts) = frame(&ctx, &view, Vec::new());
        assert!(commands.is_empty(), "{commands:?}");
        for expected in [
            "study tiny",
            "trial 2 of 6: interface keys, task lift, trial 2",
            "REST 00:42.0",
            "rest break: press Enter to continue",
            "1 of 6 trials done",
            "give up",
        ] {
            shows(&texts, expected);
        }
        // the study owns task, input, dataset and recording: Enter continues, G gives up
        let (commands, _) = frame(
            &ctx,
            &view,
            vec![
                key(Key::Enter),
                key(Key::G),
                key(Key::T),
                key(Key::I),
                key(Key::N),
                key(Key::Backspace),
                key(Key::D),
                key(Key::Escape),
            ],
        );
        assert_eq!(
            commands,
            [
                UiCommand::Quit,
                UiCommand::StudyContinue,
                UiCommand::StudyGiveUp
            ]
        );
    }

    #[test]
    fn times_read_as_minutes_and_seconds() {
        assert_eq!(format_time(0.0), "00:00.0");
        assert_eq!(format_time(83.3), "01:23.3");
        assert_eq!(format_time(3599.94), "59:59.9");
        let choices = ["a".to_string(), "b".to_string()];
        assert_eq!(next_choice(&choices, "b").as_deref(), Some("a"));
        assert_eq!(next_choice(&choices[..1], "a"), None);
    }
}

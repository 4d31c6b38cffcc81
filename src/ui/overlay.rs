//! The overlay: a status panel (task, teleop state, input health, timer, success, recording)
//! and a control panel (camera, pointing cue, recording, reset, quit) with keyboard shortcuts.
//! It reads an `OperatorView` and appends `UiCommand`s; it changes nothing else.

use egui::{Align2, Color32, Key, RichText};

use super::{OperatorView, RecordingState, TeleopState, UiCommand};

/// The keyboard shortcuts, as shown in the control panel.
pub const KEY_BINDINGS: [(&str, &str); 6] = [
    ("C", "pointing cue on/off"),
    ("1-9", "camera"),
    ("Space", "start/stop recording"),
    ("Backspace", "discard episode"),
    ("R", "reset episode"),
    ("Esc", "quit"),
];

const OK: Color32 = Color32::from_rgb(80, 200, 120);
const WARN: Color32 = Color32::from_rgb(240, 180, 40);
const BAD: Color32 = Color32::from_rgb(240, 80, 70);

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

/// Draws the overlay for one frame and appends what the operator asked for to `commands`.
pub fn draw_overlay(ctx: &egui::Context, view: &OperatorView, commands: &mut Vec<UiCommand>) {
    // keyboard shortcuts
    ctx.input(|input| {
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
        if input.key_pressed(Key::Space) {
            commands.push(recording_command(&view.recording));
        }
        if input.key_pressed(Key::Backspace) {
            commands.push(UiCommand::DiscardEpisode);
        }
        if input.key_pressed(Key::R) {
            commands.push(UiCommand::ResetEpisode);
        }
        if input.key_pressed(Key::Escape) {
            commands.push(UiCommand::Quit);
        }
    });

    egui::Window::new("status")
        .title_bar(false)
        .resizable(false)
        .movable(false)
        .anchor(Align2::LEFT_TOP, [8.0, 8.0])
        .show(ctx, |ui| {
            ui.label(RichText::new(format!("task: {}", view.task)).strong());
            let (teleop, colour) = match view.teleop {
                TeleopState::Idle => ("idle", WARN),
                TeleopState::Engaged => ("engaged", OK),
                TeleopState::Clutched => ("clutched", WARN),
            };
            ui.colored_label(colour, format!("teleop: {teleop}"));
            match &view.input {
                Some(input) => {
                    let colour = if input.ok { OK } else { BAD };
                    ui.colored_label(
                        colour,
                        format!(
                            "input: {} {:.0} Hz, last {:.0} ms ago",
                            input.device,
                            input.rate_hz,
                            1e3 * input.last_message_age_s
                        ),
                    );
                }
                None => {
                    ui.colored_label(WARN, "input: none");
                }
            }
            ui.label(format!("time: {}", format_time(view.episode_time_s)));
            let (held, needed) = view.success_hold;
            if view.success {
                ui.colored_label(OK, format!("success (held {held}/{needed})"));
            } else {
                ui.label(format!("success: not yet ({held}/{needed})"));
            }
            match &view.recording {
                RecordingState::Off => ui.label("recording: off"),
                RecordingState::Recording { episode, steps } => {
                    ui.colored_label(BAD, format!("REC episode {episode}, {steps} steps"))
                }
                RecordingState::Saved { episode, steps } => {
                    ui.colored_label(OK, format!("saved episode {episode} ({steps} steps)"))
                }
            };
            if !view.status.is_empty() {
                ui.separator();
                ui.label(&view.status);
            }
        });

    egui::Window::new("controls")
        .title_bar(false)
        .resizable(false)
        .movable(false)
        .anchor(Align2::LEFT_BOTTOM, [8.0, -8.0])
        .show(ctx, |ui| {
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
            });
            ui.horizontal(|ui| {
                let mut cue = view.pointing_cue;
                if ui.checkbox(&mut cue, "pointing cue").changed() {
                    commands.push(UiCommand::SetPointingCue(cue));
                }
                let record = match view.recording {
                    RecordingState::Recording { .. } => "stop recording",
                    _ => "record",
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
            let keys: Vec<String> = KEY_BINDINGS
                .iter()
                .map(|(key, what)| format!("{key}: {what}"))
                .collect();
            ui.small(keys.join("   "));
        });
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::ui::InputHealth;

    fn view() -> OperatorView {
        OperatorView {
            task: "lift".into(),
            teleop: TeleopState::Engaged,
            input: Some(InputHealth {
                device: "MTM right".into(),
                rate_hz: 998.0,
                last_message_age_s: 0.002,
                ok: true,
            }),
            episode_time_s: 83.3,
            success: false,
            success_hold: (3, 10),
            recording: RecordingState::Recording {
                episode: 4,
                steps: 120,
            },
            cameras: vec!["agentview".into(), "frontview".into()],
            camera: "agentview".into(),
            pointing_cue: true,
            status: String::new(),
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
            "teleop: engaged",
            "input: MTM right 998 Hz, last 2 ms ago",
            "time: 01:23.3",
            "success: not yet (3/10)",
            "REC episode 4, 120 steps",
            "stop recording",
        ] {
            assert!(
                texts.iter().any(|t| t == expected),
                "{expected:?} not in {texts:?}"
            );
        }
    }

    #[test]
    fn keys_become_commands() {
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
                key(Key::Space),
                key(Key::Escape),
            ],
        );
        assert_eq!(
            commands,
            [
                UiCommand::SetPointingCue(false),
                UiCommand::SelectCamera("frontview".into()),
                UiCommand::StopRecording,
                UiCommand::Quit,
            ]
        );
        assert!(commands[0].is_view_command() && commands[1].is_view_command());
        assert!(!commands[2].is_view_command());
        // not recording: Space starts a recording
        let idle = OperatorView {
            recording: RecordingState::Off,
            ..view
        };
        let (commands, _) = frame(&ctx, &idle, vec![key(Key::Space)]);
        assert_eq!(commands, [UiCommand::StartRecording]);
    }

    #[test]
    fn times_read_as_minutes_and_seconds() {
        assert_eq!(format_time(0.0), "00:00.0");
        assert_eq!(format_time(83.3), "01:23.3");
        assert_eq!(format_time(3599.94), "59:59.9");
    }
}

//! The web page's messages (JSON text over the WebSocket) and how an XR device's samples become
//! the master's raw input: the pose as it is, the trigger (or the phone's slider) as the
//! gripper angle, the hold-to-move button as the clutch (moving while held, the inverse of the
//! MTM's clutch pedal), and a session as the operator's presence. Pure: the server and the
//! simulated phone / VR operators of `study` use the same conversion.

use serde::Deserialize;
use serde_json::Value;

use crate::teleop::config::{MappingConfig, WebDevice};
use crate::teleop::input::{Pedal, RawInput};

/// One frame of an XR device, as the page sends it.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct XrSample {
    /// Counts the page's frames from 1.
    pub seq: u64,
    /// When the page sent it: ms since the Unix epoch (`performance.timeOrigin + now`).
    pub sent_unix_ms: f64,
    /// The controller's grip pose (VR) or the phone's viewer pose, in the XR session's
    /// reference space (x right, y up, z toward the user at the session's start; metres).
    pub position_m: [f64; 3],
    pub orientation_xyzw: [f64; 4],
    /// Gripper command, 0 open .. 1 closed (the VR trigger, the phone's slider).
    pub trigger: f64,
    /// The hold-to-move button is held (VR grip button, the phone's on-screen button).
    pub move_held: bool,
}

/// What the page says.
#[derive(Clone, Debug, PartialEq)]
pub enum ClientMessage {
    Hello {
        device: String,
        mode: String,
    },
    Sample(XrSample),
    /// The XR session ended.
    End,
}

/// Not a message of the protocol (bad JSON, a missing field, a wrong type).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Malformed;

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct PoseWire {
    #[serde(rename = "type")]
    _kind: String,
    seq: u64,
    t_ms: Value,
    p: [Value; 3],
    q: [Value; 4],
    trigger: Value,
    #[serde(rename = "move")]
    move_held: bool,
}

/// JSON has no NaN or infinity: the page's `JSON.stringify` writes them as null, which reads back
/// as NaN here (and validation rejects it as non-finite, counted). Anything else non-numeric is
/// malformed.
fn number(v: &Value) -> Result<f64, Malformed> {
    match v {
        Value::Number(n) => n.as_f64().ok_or(Malformed),
        Value::Null => Ok(f64::NAN),
        _ => Err(Malformed),
    }
}

/// Parses one text message.
pub fn parse_message(text: &str) -> Result<ClientMessage, Malformed> {
    let value: Value = serde_json::from_str(text).map_err(|_| Malformed)?;
    let kind = value.get("type").and_then(Value::as_str).ok_or(Malformed)?;
    match kind {
        "pose" => {
            let wire: PoseWire = serde_json::from_value(value).map_err(|_| Malformed)?;
            let [px, py, pz] = &wire.p;
            let [qx, qy, qz, qw] = &wire.q;
            Ok(ClientMessage::Sample(XrSample {
                seq: wire.seq,
                sent_unix_ms: number(&wire.t_ms)?,
                position_m: [number(px)?, number(py)?, number(pz)?],
                orientation_xyzw: [number(qx)?, number(qy)?, number(qz)?, number(qw)?],
                trigger: number(&wire.trigger)?,
                move_held: wire.move_held,
            }))
        }
        "hello" => {
            let field = |name: &str| {
                value
                    .get(name)
                    .and_then(Value::as_str)
                    .map(str::to_string)
                    .ok_or(Malformed)
            };
            Ok(ClientMessage::Hello {
                device: field("device")?,
                mode: field("mode")?,
            })
        }
        "end" => Ok(ClientMessage::End),
        _ => Err(Malformed),
    }
}

/// Turns an XR device's samples into the master's raw input, keeping what changed between them
/// (the clutch and presence are events; the pose and gripper come with every sample).
#[derive(Clone, Debug)]
pub struct XrInput {
    device: WebDevice,
    closed_angle_rad: f64,
    open_angle_rad: f64,
    present: bool,
    moving: Option<bool>,
}

impl XrInput {
    /// `mapping` gives the gripper's angle range (the trigger spans it).
    pub fn new(device: WebDevice, mapping: &MappingConfig) -> Self {
        Self {
            device,
            closed_angle_rad: mapping.gripper_closed_angle_rad,
            open_angle_rad: mapping.gripper_open_angle_rad,
            present: false,
            moving: None,
        }
    }

    pub fn device(&self) -> WebDevice {
        self.device
    }

    /// The master gripper angle a trigger value maps to (0 open .. 1 closed; outside [0, 1]
    /// clamped, NaN kept so that validation rejects it).
    pub fn gripper_angle_rad(&self, trigger: f64) -> f64 {
        let closed_fraction = if trigger.is_nan() {
            trigger
        } else {
            trigger.clamp(0.0, 1.0)
        };
        self.open_angle_rad + (self.closed_angle_rad - self.open_angle_rad) * closed_fraction
    }

    /// The raw inputs of one sample, in order: presence (the first sample of a session), the
    /// clutch when the hold-to-move button changed (released = moving), the pose, the gripper.
    /// Stamps are the page's send time (s since the Unix epoch), which makes the link measure
    /// the transport latency.
    pub fn sample(&mut self, s: &XrSample) -> Vec<RawInput> {
        let mut out = Vec::with_capacity(4);
        if !self.present {
            self.present = true;
            out.push(RawInput::Pedal {
                pedal: Pedal::OperatorPresent,
                pressed: true,
            });
        }
        if self.moving != Some(s.move_held) {
            self.moving = Some(s.move_held);
            out.push(RawInput::Pedal {
                pedal: Pedal::Clutch,
                pressed: !s.move_held,
            });
        }
        let stamp_secs = s.sent_unix_ms / 1e3;
        out.push(RawInput::pose_from_quaternion_xyzw(
            s.position_m,
            s.orientation_xyzw,
            stamp_secs,
        ));
        out.push(RawInput::Gripper {
            angle_rad: self.gripper_angle_rad(s.trigger),
            stamp_secs,
        });
        out
    }

    /// The session ended or the page went away: the robot holds (clutch pressed, operator
    /// absent) until a new session's first sample.
    pub fn end(&mut self) -> Vec<RawInput> {
        let mut out = Vec::new();
        if self.moving != Some(false) && self.moving.is_some() {
            out.push(RawInput::Pedal {
                pedal: Pedal::Clutch,
                pressed: true,
            });
        }
        if self.present {
            out.push(RawInput::Pedal {
                pedal: Pedal::OperatorPresent,
                pressed: false,
            });
        }
        self.present = false;
        self.moving = None;
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn pose_text(q: &str, trigger: &str, moving: bool) -> String {
        format!(
            r#"{{"type":"pose","seq":3,"t_ms":1766000000123.5,"p":[0.1,1.2,-0.3],"q":{q},"trigger":{trigger},"move":{moving}}}"#
        )
    }

    #[test]
    fn parses_the_pages_messages_and_refuses_anything_else() {
        match parse_message(&pose_text("[0,0,0,1]", "0.25", true)).unwrap() {
            ClientMessage::Sample(s) => {
                assert_eq!(s.seq, 3);
                assert_eq!(s.sent_unix_ms, 1_766_000_000_123.5);
                assert_eq!(s.position_m, [0.1, 1.2, -0.3]);
                assert_eq!(s.orientation_xyzw, [0.0, 0.0, 0.0, 1.0]);
                assert_eq!(s.trigger, 0.25);
                assert!(s.move_held);
            }
            other => panic!("{other:?}"),
        }
        // NaN arrives as null: parsed to NaN, for validation to reject and count
        match parse_message(&pose_text("[null,0,0,1]", "null", false)).unwrap() {
            ClientMessage::Sample(s) => {
                assert!(s.orientation_xyzw[0].is_nan() && s.trigger.is_nan());
            }
            other => panic!("{other:?}"),
        }
        assert_eq!(
            parse_message(
                r#"{"type":"hello","device":"vr","mode":"immersive-vr","user_agent":"x"}"#
            ),
            Ok(ClientMessage::Hello {
                device: "vr".into(),
                mode: "immersive-vr".into()
            })
        );
        assert_eq!(parse_message(r#"{"type":"end"}"#), Ok(ClientMessage::End));
        for bad in [
            "not json".to_string(),
            "[1,2]".into(),
            r#"{"type":"run","cmd":"rm -rf /"}"#.into(),
            r#"{"type":"pose"}"#.into(),
            pose_text("[0,0,1]", "0", true),
            pose_text("[0,0,0,\"1\"]", "0", true),
            pose_text("[0,0,0,1]", "true", true),
            pose_text("[0,0,0,1]", "0", true).replace("\"seq\":3", "\"seq\":-3"),
            pose_text("[0,0,0,1]", "0", true).replace('}', ",\"file\":\"/etc/passwd\"}"),
            r#"{"type":"hello","device":"vr"}"#.into(),
        ] {
            assert_eq!(parse_message(&bad), Err(Malformed), "{bad}");
        }
    }

    #[test]
    fn samples_become_presence_clutch_pose_and_gripper() {
        let mapping = MappingConfig::default();
        let mut xr = XrInput::new(WebDevice::Vr, &mapping);
        let sample = |trigger: f64, move_held: bool| XrSample {
            seq: 1,
            sent_unix_ms: 2_000.0,
            position_m: [0.1, 0.2, 0.3],
            orientation_xyzw: [0.0, 0.0, 0.0, 1.0],
            trigger,
            move_held,
        };
        let first = xr.sample(&sample(0.0, false));
        assert_eq!(first.len(), 4);
        assert_eq!(
            first[0],
            RawInput::Pedal {
                pedal: Pedal::OperatorPresent,
                pressed: true
            }
        );
        assert_eq!(
            first[1],
            RawInput::Pedal {
                pedal: Pedal::Clutch,
                pressed: true
            },
            "not holding the move button: clutched"
        );
        match &first[2] {
            RawInput::Pose {
                translation_m,
                stamp_secs,
                rotation_rows,
            } => {
                assert_eq!(*translation_m, [0.1, 0.2, 0.3]);
                assert_eq!(*stamp_secs, 2.0);
                assert_eq!(rotation_rows[0], [1.0, 0.0, 0.0]);
            }
            other => panic!("{other:?}"),
        }
        assert_eq!(
            first[3],
            RawInput::Gripper {
                angle_rad: mapping.gripper_open_angle_rad,
                stamp_secs: 2.0
            },
            "trigger released: open"
        );
        // holding the move button releases the clutch once; a full trigger closes the gripper
        let moving = xr.sample(&sample(1.0, true));
        assert_eq!(moving.len(), 3);
        assert_eq!(
            moving[0],
            RawInput::Pedal {
                pedal: Pedal::Clutch,
                pressed: false
            }
        );
        assert!(
            matches!(moving[2], RawInput::Gripper { angle_rad, .. } if angle_rad == mapping.gripper_closed_angle_rad)
        );
        assert_eq!(xr.sample(&sample(2.0, true)).len(), 2, "nothing changed");
        let half = xr.gripper_angle_rad(0.5);
        assert!((half - mapping.gripper_open_angle_rad / 2.0).abs() < 1e-12);
        assert!(xr.gripper_angle_rad(f64::NAN).is_nan());
        assert_eq!(
            xr.end(),
            vec![
                RawInput::Pedal {
                    pedal: Pedal::Clutch,
                    pressed: true
                },
                RawInput::Pedal {
                    pedal: Pedal::OperatorPresent,
                    pressed: false
                }
            ]
        );
        assert!(xr.end().is_empty());
        assert_eq!(xr.sample(&sample(0.0, true)).len(), 4, "a new session");
    }
}

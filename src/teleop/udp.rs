//! The `udp` backend: sawSocketStreamer's JSON datagrams (one key per datagram: `measured_cp`,
//! `gripper/measured_js`, pedal events), received on a loopback port by a named thread.

use std::net::{SocketAddr, UdpSocket};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use nalgebra::Vector3;
use serde_json::Value;

use super::config::UdpConfig;
use super::device::{DeviceError, MasterDevice};
use super::haptics::WrenchSink;
use super::input::{InputLink, Pedal, RawInput};

/// What one datagram says, before validation.
#[derive(Clone, Debug, PartialEq)]
pub enum Datagram {
    Input(RawInput),
    /// A key we do not use (other read commands the streamer is configured to send).
    Ignored,
}

fn number(v: &Value) -> Option<f64> {
    // serde_json has no NaN/inf; a streamer may write them as strings or null
    match v {
        Value::Number(n) => n.as_f64(),
        Value::String(s) => s.trim().parse::<f64>().ok(),
        Value::Null => Some(f64::NAN),
        _ => None,
    }
}

fn vector3(v: &Value) -> Option<[f64; 3]> {
    let a = v.as_array()?;
    if a.len() != 3 {
        return None;
    }
    Some([number(&a[0])?, number(&a[1])?, number(&a[2])?])
}

fn stamp_and_validity(payload: &Value) -> Option<f64> {
    let stamp = payload.get("Timestamp").map_or(Some(1.0), number)?;
    // `Valid: false` is the dVRK's "no data", the same as a zero stamp
    match payload.get("Valid") {
        Some(Value::Bool(false)) => Some(0.0),
        Some(Value::Bool(true)) | None => Some(stamp),
        Some(_) => None,
    }
}

fn pedal_state(payload: &Value) -> Option<bool> {
    let word = match payload {
        Value::Bool(b) => return Some(*b),
        Value::Number(n) => {
            let x = n.as_f64()?;
            return if x == 1.0 {
                Some(true)
            } else if x == 0.0 {
                Some(false)
            } else {
                None
            };
        }
        Value::String(s) => s.as_str(),
        Value::Object(_) => payload.get("Type")?.as_str()?,
        _ => return None,
    };
    match word.to_ascii_uppercase().as_str() {
        "PRESSED" => Some(true),
        "RELEASED" => Some(false),
        _ => None,
    }
}

/// A datagram that is not JSON, or not the layout its key needs.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Malformed;

/// Parses one datagram.
pub fn parse_datagram(bytes: &[u8], config: &UdpConfig) -> Result<Datagram, Malformed> {
    parse(bytes, config).ok_or(Malformed)
}

fn parse(bytes: &[u8], config: &UdpConfig) -> Option<Datagram> {
    let value: Value = serde_json::from_slice(bytes).ok()?;
    let object = value.as_object()?;
    let mut entries = object.iter();
    let (key, payload) = entries.next()?;
    if entries.next().is_some() {
        return None;
    }
    if *key == config.pose_key {
        let position = payload.get("Position")?;
        let rows = position.get("Rotation").and_then(Value::as_array)?;
        if rows.len() != 3 {
            return None;
        }
        let mut rotation_rows = [[0.0; 3]; 3];
        for (i, row) in rows.iter().enumerate() {
            rotation_rows[i] = vector3(row)?;
        }
        let translation_m = position.get("Translation").and_then(vector3)?;
        let stamp_secs = stamp_and_validity(payload)?;
        Some(Datagram::Input(RawInput::Pose {
            rotation_rows,
            translation_m,
            stamp_secs,
        }))
    } else if *key == config.gripper_key {
        let position = payload.get("Position").and_then(Value::as_array)?;
        let angle_rad = number(position.first()?)?;
        let stamp_secs = stamp_and_validity(payload)?;
        Some(Datagram::Input(RawInput::Gripper {
            angle_rad,
            stamp_secs,
        }))
    } else if *key == config.clutch_key || *key == config.operator_present_key {
        let pedal = if *key == config.clutch_key {
            Pedal::Clutch
        } else {
            Pedal::OperatorPresent
        };
        let pressed = pedal_state(payload)?;
        Some(Datagram::Input(RawInput::Pedal { pedal, pressed }))
    } else {
        Some(Datagram::Ignored)
    }
}

/// A sawSocketStreamer receiver.
pub struct UdpMaster {
    link: Arc<InputLink>,
    sink: Arc<UdpWrenchSink>,
    local_addr: SocketAddr,
    stop: Arc<AtomicBool>,
    thread: Option<JoinHandle<()>>,
}

impl std::fmt::Debug for UdpMaster {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("UdpMaster")
            .field("local_addr", &self.local_addr)
            .finish()
    }
}

/// No datagram for this long: not connected.
const UDP_SILENCE: Duration = Duration::from_secs(1);

impl UdpMaster {
    /// Binds `config.bind` (port 0 picks a free one; see `local_addr`) and starts the receiver.
    pub fn open(config: &UdpConfig, link: Arc<InputLink>) -> Result<Self, DeviceError> {
        let socket = UdpSocket::bind(config.bind_addr()?)?;
        socket.set_read_timeout(Some(Duration::from_millis(50)))?;
        let local_addr = socket.local_addr()?;
        let receiver = socket.try_clone()?;
        let stop = Arc::new(AtomicBool::new(false));
        let peer = Arc::new(Mutex::new(None));
        let (scheduled_tx, scheduled) = std::sync::mpsc::channel();
        let thread = std::thread::Builder::new()
            .name("teleop-udp".into())
            .spawn({
                let (link, stop, peer, config) =
                    (link.clone(), stop.clone(), peer.clone(), config.clone());
                move || {
                    let _ = scheduled_tx.send(match config.realtime_priority {
                        0 => Ok(()),
                        priority => set_realtime_priority(priority),
                    });
                    receive_loop(receiver, &config, &link, &stop, &peer)
                }
            })?;
        let outcome = scheduled
            .recv()
            .unwrap_or_else(|e| Err(format!("the receiver thread: {e}")));
        let scheduling = match (config.realtime_priority, outcome) {
            (0, _) => String::new(),
            (priority, Ok(())) => format!(" (real-time priority {priority})"),
            (priority, Err(why)) => {
                tracing::warn!(
                    "backend.udp.realtime_priority {priority} refused ({why}): normal scheduling"
                );
                format!(" (real-time priority {priority} refused: {why}; normal scheduling)")
            }
        };
        link.set_detail(format!("listening on udp {local_addr}{scheduling}"));
        Ok(Self {
            link,
            sink: Arc::new(UdpWrenchSink { socket, peer }),
            local_addr,
            stop,
            thread: Some(thread),
        })
    }

    pub fn local_addr(&self) -> SocketAddr {
        self.local_addr
    }
}

/// Makes the calling thread SCHED_FIFO at `priority` (1-99).
fn set_realtime_priority(priority: u8) -> Result<(), String> {
    #[cfg(target_os = "linux")]
    {
        let param = libc::sched_param {
            sched_priority: i32::from(priority),
        };
        // SAFETY: pthread_self() names this live thread and `param` is a valid sched_param
        // that outlives the call
        let rc =
            unsafe { libc::pthread_setschedparam(libc::pthread_self(), libc::SCHED_FIFO, &param) };
        if rc == 0 {
            Ok(())
        } else {
            Err(std::io::Error::from_raw_os_error(rc).to_string())
        }
    }
    #[cfg(not(target_os = "linux"))]
    {
        let _ = priority;
        Err("real-time priority is only implemented on Linux".into())
    }
}

fn receive_loop(
    socket: UdpSocket,
    config: &UdpConfig,
    link: &InputLink,
    stop: &AtomicBool,
    peer: &Mutex<Option<SocketAddr>>,
) {
    // sawSocketStreamer datagrams are small; 64 KiB takes any UDP payload whole
    let mut buffer = vec![0u8; 65_536];
    let mut last_datagram: Option<Instant> = None;
    while !stop.load(Ordering::Relaxed) {
        match socket.recv_from(&mut buffer) {
            Ok((len, from)) => {
                let received_at = Instant::now();
                if last_datagram.is_none() {
                    link.set_detail(format!("receiving from {from}"));
                }
                last_datagram = Some(received_at);
                link.set_connected(true);
                if let Ok(mut p) = peer.lock() {
                    *p = Some(from);
                }
                match parse_datagram(&buffer[..len], config) {
                    Ok(Datagram::Input(input)) => {
                        // rejections are counted by the link
                        let _ = link.push(input, received_at);
                    }
                    Ok(Datagram::Ignored) => {}
                    Err(Malformed) => link.reject_malformed(),
                }
            }
            Err(e)
                if matches!(
                    e.kind(),
                    std::io::ErrorKind::WouldBlock | std::io::ErrorKind::TimedOut
                ) =>
            {
                if last_datagram.is_some_and(|t| t.elapsed() > UDP_SILENCE) {
                    link.set_connected(false);
                }
            }
            Err(e) => {
                // e.g. ICMP port unreachable after sending feedback to a gone streamer
                tracing::debug!("udp receive: {e}");
                std::thread::sleep(Duration::from_millis(5));
            }
        }
    }
}

impl MasterDevice for UdpMaster {
    fn name(&self) -> &'static str {
        "udp"
    }

    fn link(&self) -> &Arc<InputLink> {
        &self.link
    }

    fn wrench_sink(&self) -> Option<Arc<dyn WrenchSink>> {
        Some(self.sink.clone())
    }

    /// Sends `{"move_cp": {"Goal": {"Rotation": rows, "Translation": [x, y, z]}}}` to the
    /// streamer, which calls the arm's `move_cp` (a trajectory to the goal).
    fn move_tip(&self, base_from_tip: &crate::spatial::Se3) -> Result<(), DeviceError> {
        if !base_from_tip.is_finite() {
            return Err(DeviceError::Backend("non-finite master goal".into()));
        }
        let r = &base_from_tip.rotation;
        let rows: Vec<[f64; 3]> = (0..3).map(|i| [r[(i, 0)], r[(i, 1)], r[(i, 2)]]).collect();
        let t = &base_from_tip.translation;
        let message = serde_json::json!({
            "move_cp": { "Goal": { "Rotation": rows, "Translation": [t.x, t.y, t.z] } }
        });
        self.sink
            .send_text(&message.to_string())
            .map_err(DeviceError::Backend)
    }

    fn can_move(&self) -> bool {
        true
    }
}

/// Sends `{"body/servo_cf": {"Force": [fx, fy, fz, tx, ty, tz]}}` to the streamer (the last
/// sender), which calls the arm's `body/servo_cf` command.
struct UdpWrenchSink {
    socket: UdpSocket,
    peer: Arc<Mutex<Option<SocketAddr>>>,
}

impl UdpWrenchSink {
    /// One datagram to the streamer (the last sender).
    fn send_text(&self, text: &str) -> Result<(), String> {
        let peer = self
            .peer
            .lock()
            .ok()
            .and_then(|p| *p)
            .ok_or_else(|| "no streamer has sent to us yet".to_string())?;
        self.socket
            .send_to(text.as_bytes(), peer)
            .map_err(|e| e.to_string())?;
        Ok(())
    }
}

impl WrenchSink for UdpWrenchSink {
    fn send(&self, force_n: Vector3<f64>, torque_nm: Vector3<f64>) -> Result<(), String> {
        super::device::check_wrench_finite(&force_n, &torque_nm).map_err(|e| e.to_string())?;
        let values = [
            force_n.x,
            force_n.y,
            force_n.z,
            torque_nm.x,
            torque_nm.y,
            torque_nm.z,
        ];
        let message = serde_json::json!({ "body/servo_cf": { "Force": values } });
        self.send_text(&message.to_string())
    }
}

impl Drop for UdpMaster {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        if let Some(thread) = self.thread.take() {
            let _ = thread.join();
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parses_streamer_pose_gripper_and_pedals_and_flags_bad_ones() {
        let config = UdpConfig::default();
        let pose = br#"{"measured_cp":{"AutomaticTimestamp":false,"MovingFrame":"MTML","Position":{"Rotation":[[1,0,0],[0,1,0],[0,0,1]],"Translation":[0.1,-0.2,0.3]},"ReferenceFrame":"MTML_base","Timestamp":12.5,"Valid":true}}"#;
        match parse_datagram(pose, &config).unwrap() {
            Datagram::Input(RawInput::Pose {
                translation_m,
                stamp_secs,
                rotation_rows,
            }) => {
                assert_eq!(translation_m, [0.1, -0.2, 0.3]);
                assert_eq!(stamp_secs, 12.5);
                assert_eq!(rotation_rows[2], [0.0, 0.0, 1.0]);
            }
            other => panic!("{other:?}"),
        }
        let invalid = br#"{"measured_cp":{"Position":{"Rotation":[[1,0,0],[0,1,0],[0,0,1]],"Translation":[0,0,0]},"Timestamp":3.0,"Valid":false}}"#;
        assert!(matches!(
            parse_datagram(invalid, &config),
            Ok(Datagram::Input(RawInput::Pose { stamp_secs, .. })) if stamp_secs == 0.0
        ));
        let gripper = br#"{"gripper/measured_js":{"Name":["gripper"],"Position":[0.52],"Velocity":[],"Effort":[],"Timestamp":1.0,"Valid":true}}"#;
        assert_eq!(
            parse_datagram(gripper, &config),
            Ok(Datagram::Input(RawInput::Gripper {
                angle_rad: 0.52,
                stamp_secs: 1.0
            }))
        );
        for (text, pressed) in [
            (&br#"{"clutch":{"Type":"PRESSED"}}"#[..], true),
            (br#"{"clutch":false}"#, false),
            (br#"{"clutch":1}"#, true),
        ] {
            assert_eq!(
                parse_datagram(text, &config),
                Ok(Datagram::Input(RawInput::Pedal {
                    pedal: Pedal::Clutch,
                    pressed
                }))
            );
        }
        assert_eq!(
            parse_datagram(br#"{"measured_js":{"Position":[1,2]}}"#, &config),
            Ok(Datagram::Ignored)
        );
        for bad in [
            &b"{not json"[..],
            b"[1,2,3]",
            b"{}",
            br#"{"measured_cp":{"Position":{"Rotation":[[1,0,0],[0,1,0]],"Translation":[0,0,0]}}}"#,
            br#"{"measured_cp":{"Position":{"Rotation":[[1,0,0],[0,1,0],[0,0,1]],"Translation":[0,"x",0]}}}"#,
            br#"{"gripper/measured_js":{"Position":[]}}"#,
            br#"{"clutch":"maybe"}"#,
        ] {
            assert_eq!(
                parse_datagram(bad, &config),
                Err(Malformed),
                "{}",
                String::from_utf8_lossy(bad)
            );
        }
        // NaN written as a string parses to NaN, which validation then rejects
        let nan = br#"{"measured_cp":{"Position":{"Rotation":[[1,0,0],[0,1,0],[0,0,1]],"Translation":["NaN",0,0]},"Timestamp":1.0}}"#;
        assert!(matches!(
            parse_datagram(nan, &config),
            Ok(Datagram::Input(RawInput::Pose { translation_m, .. })) if translation_m[0].is_nan()
        ));
    }

    /// The scheduling policy and priority of this process's thread named `name` (Linux:
    /// /proc/self/task/*/{comm,stat}; fields 41 and 40 of stat are policy and rt_priority).
    #[cfg(target_os = "linux")]
    fn thread_policy(name: &str) -> Option<(u32, u32)> {
        for task in std::fs::read_dir("/proc/self/task").ok()?.flatten() {
            let comm = std::fs::read_to_string(task.path().join("comm")).unwrap_or_default();
            if comm.trim() != name {
                continue;
            }
            let stat = std::fs::read_to_string(task.path().join("stat")).ok()?;
            // the fields after the parenthesised name, which may hold spaces
            let fields: Vec<&str> = stat.rsplit_once(')')?.1.split_whitespace().collect();
            // fields[0] is stat's field 3
            let field = |n: usize| fields.get(n - 3)?.parse().ok();
            return Some((field(41)?, field(40)?));
        }
        None
    }

    #[cfg(target_os = "linux")]
    #[test]
    fn a_realtime_priority_makes_the_receiver_sched_fifo_or_says_why_not() {
        let config = UdpConfig {
            bind: "127.0.0.1:0".into(),
            realtime_priority: 20,
            ..UdpConfig::default()
        };
        let link = InputLink::new(crate::teleop::config::InputLimits::default());
        let master = UdpMaster::open(&config, link.clone()).unwrap();
        let detail = link.status(std::time::Instant::now()).detail;
        let (policy, priority) = thread_policy("teleop-udp").expect("the receiver thread");
        println!("{detail}: policy {policy}, priority {priority}");
        if detail.contains("refused") {
            // no CAP_SYS_NICE / rtprio limit here: normal scheduling, and the status says so
            assert_eq!((policy, priority), (0, 0), "{detail}");
        } else {
            assert!(detail.contains("real-time priority 20"), "{detail}");
            assert_eq!((policy, priority), (libc::SCHED_FIFO as u32, 20));
        }
        drop(master);
        let too_high = UdpConfig {
            realtime_priority: 100,
            ..config
        };
        assert!(UdpMaster::open(&too_high, InputLink::new(Default::default())).is_err());
    }
}

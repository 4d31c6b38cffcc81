//! The operator window under a virtual X server (Xvfb, installed by scripts/install-deps.sh),
//! with the simulation running on lavapipe: `ds4d` alone and `ds4d gui` open a window, draw
//! frames, and a capture of the window (X11 GetImage) is not blank; real X key events (the
//! XTEST extension, as xdotool sends them) reach the keyboard device through winit and the
//! overlay, the robot moves, and Esc quits; refusals exit 2 with the reason.
#![cfg(feature = "gui")]

mod cli_common;

use std::io::IoSlice;
use std::path::Path;
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use x11rb::connection::{Connection, RequestConnection};
use x11rb::protocol::xproto::{self, ConnectionExt as _};
use x11rb::xcb_ffi::XCBConnection;

use cli_common::json;

/// The tests that run the simulation in a window take turns: on a 2-core machine, several
/// wall-paced simulations and software renderers at once would starve each other.
static WINDOW_TESTS: std::sync::Mutex<()> = std::sync::Mutex::new(());

/// An Xvfb server on a display of its own, killed on drop.
struct VirtualDisplay {
    server: Child,
    display: String,
}

impl VirtualDisplay {
    /// Starts Xvfb on a display number it picks itself (`-displayfd`): Xvfb writes the number
    /// to the pipe only once it accepts connections, so parallel tests and other X servers on
    /// the machine never collide and nothing connects before the server is ready.
    fn start() -> VirtualDisplay {
        use std::io::BufRead;
        let mut server = Command::new("Xvfb")
            .args([
                "-displayfd",
                "1",
                "-screen",
                "0",
                "1280x800x24",
                "-nolisten",
                "tcp",
            ])
            .stdout(Stdio::piped())
            .stderr(Stdio::null())
            .spawn()
            .expect("Xvfb runs (scripts/install-deps.sh installs the xvfb package)");
        let stdout = server.stdout.take().expect("Xvfb stdout is piped");
        let (sender, receiver) = std::sync::mpsc::channel();
        std::thread::spawn(move || {
            let mut reader = std::io::BufReader::new(stdout);
            let mut line = String::new();
            let _ = reader.read_line(&mut line);
            let _ = sender.send(line);
            // Keep the pipe open (and drained) for as long as the server lives.
            let _ = std::io::copy(&mut reader, &mut std::io::sink());
        });
        let line = match receiver.recv_timeout(Duration::from_secs(20)) {
            Ok(line) => line,
            Err(_) => {
                let _ = server.kill();
                panic!("Xvfb did not report a display within 20 s");
            }
        };
        let number: u32 = line
            .trim()
            .parse()
            .unwrap_or_else(|_| panic!("Xvfb -displayfd wrote {line:?}, not a display number"));
        VirtualDisplay {
            server,
            display: format!(":{number}"),
        }
    }
}

impl Drop for VirtualDisplay {
    fn drop(&mut self) {
        let _ = self.server.kill();
        let _ = self.server.wait();
    }
}

fn ds4d_command(args: &[&str], display: Option<&str>, dir: &Path) -> Command {
    let mut command = cli_common::ds4d_command(args);
    command
        .current_dir(dir)
        .env_remove("WAYLAND_DISPLAY")
        .env("RUST_LOG", "warn");
    match display {
        Some(display) => command.env("DISPLAY", display),
        None => command.env_remove("DISPLAY"),
    };
    command
}

fn ds4d(args: &[&str], display: Option<&str>, dir: &Path) -> (i32, String, String) {
    cli_common::output(&mut ds4d_command(args, display, dir))
}

fn scratch_dir(name: &str) -> std::path::PathBuf {
    let dir = std::env::temp_dir().join(format!("ds4d-ui-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

/// Starts `ds4d ARGS` in `dir` on the virtual display, its output piped, and waits for its
/// window (title starting with `title`): the process, a client of the display and the window
/// with its size.
fn open_window(
    args: &[&str],
    x: &VirtualDisplay,
    dir: &Path,
    title: &str,
) -> (Child, XClient, (xproto::Window, u16, u16)) {
    let child = ds4d_command(args, Some(&x.display), dir)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("ds4d runs");
    let client = XClient::connect(&x.display);
    let window = client.wait_for_window(title, Duration::from_secs(60));
    (child, client, window)
}

/// Waits for the window's process to end; it must exit 0. Its stdout and stderr.
fn exit_ok(child: Child) -> (String, String) {
    let out = child.wait_with_output().unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout).to_string();
    let stderr = String::from_utf8_lossy(&out.stderr).to_string();
    assert_eq!(out.status.code(), Some(0), "{stdout}{stderr}");
    (stdout, stderr)
}

/// `ds4d gui --study FILE` for operator P1 into `out`, small and without images, with a JSON
/// report.
fn study_gui_args(study_file: &str) -> [&str; 11] {
    [
        "gui",
        "--study",
        study_file,
        "--operator",
        "P1",
        "--out",
        "out",
        "--size",
        "640x360",
        "--no-images",
        "--json",
    ]
}

/// A client of the virtual display: finds the ds4d window, captures it, types into it.
struct XClient {
    conn: XCBConnection,
    root: xproto::Window,
    xtest_opcode: u8,
    min_keycode: u8,
    keysyms_per_keycode: u8,
    keysyms: Vec<u32>,
}

impl XClient {
    fn connect(display: &str) -> XClient {
        let name = std::ffi::CString::new(display).unwrap();
        let (conn, screen) =
            XCBConnection::connect(Some(name.as_c_str())).expect("connect to Xvfb");
        let root = conn.setup().roots[screen].root;
        let xtest = conn.query_extension(b"XTEST").unwrap().reply().unwrap();
        assert!(xtest.present, "Xvfb has the XTEST extension");
        let (min, max) = (conn.setup().min_keycode, conn.setup().max_keycode);
        let mapping = conn
            .get_keyboard_mapping(min, max - min + 1)
            .unwrap()
            .reply()
            .unwrap();
        XClient {
            root,
            xtest_opcode: xtest.major_opcode,
            min_keycode: min,
            keysyms_per_keycode: mapping.keysyms_per_keycode,
            keysyms: mapping.keysyms,
            conn,
        }
    }

    /// The top-level window whose name starts with `prefix`, once it is mapped.
    fn wait_for_window(&self, prefix: &str, timeout: Duration) -> (xproto::Window, u16, u16) {
        let deadline = Instant::now() + timeout;
        loop {
            let tree = self.conn.query_tree(self.root).unwrap().reply().unwrap();
            for window in tree.children {
                let name = self
                    .conn
                    .get_property(
                        false,
                        window,
                        xproto::AtomEnum::WM_NAME,
                        xproto::AtomEnum::ANY,
                        0,
                        256,
                    )
                    .unwrap()
                    .reply()
                    .unwrap();
                let attributes = self
                    .conn
                    .get_window_attributes(window)
                    .unwrap()
                    .reply()
                    .unwrap();
                if name.value.starts_with(prefix.as_bytes())
                    && attributes.map_state == xproto::MapState::VIEWABLE
                {
                    let geometry = self.conn.get_geometry(window).unwrap().reply().unwrap();
                    return (window, geometry.width, geometry.height);
                }
            }
            assert!(
                Instant::now() < deadline,
                "no window named {prefix:?} appeared"
            );
            std::thread::sleep(Duration::from_millis(100));
        }
    }

    /// The window's pixels as RGB.
    fn capture(&self, window: xproto::Window, width: u16, height: u16) -> Vec<[u8; 3]> {
        let image = self
            .conn
            .get_image(
                xproto::ImageFormat::Z_PIXMAP,
                window,
                0,
                0,
                width,
                height,
                !0,
            )
            .unwrap()
            .reply()
            .unwrap();
        assert_eq!(image.depth, 24);
        // 32 bits per pixel, little-endian BGRX
        image
            .data
            .chunks_exact(4)
            .map(|p| [p[2], p[1], p[0]])
            .collect()
    }

    fn keycode(&self, keysym: u32) -> u8 {
        let per = self.keysyms_per_keycode as usize;
        let index = self
            .keysyms
            .chunks(per)
            .position(|syms| syms.first() == Some(&keysym))
            .unwrap_or_else(|| panic!("no keycode for keysym {keysym:#x}"));
        self.min_keycode + index as u8
    }

    /// XTEST FakeInput (the request xdotool sends): a key press or release.
    fn fake_key(&self, press: bool, keycode: u8) {
        let mut request = [0u8; 36];
        request[0] = self.xtest_opcode;
        request[1] = 2; // FakeInput
        request[2..4].copy_from_slice(&9u16.to_ne_bytes()); // length in 4-byte units
        request[4] = if press { 2 } else { 3 }; // KeyPress, KeyRelease
        request[5] = keycode;
        // time 0 (now), root None, rootX/Y 0, device 0: all zero
        self.conn
            .send_request_without_reply(&[IoSlice::new(&request)], Vec::new())
            .unwrap()
            .check()
            .unwrap();
    }

    /// Focuses the window and taps each key (keysyms) with a pause after each.
    fn type_keys(&self, window: xproto::Window, keysyms: &[u32], pause: Duration) {
        self.conn
            .set_input_focus(xproto::InputFocus::PARENT, window, x11rb::CURRENT_TIME)
            .unwrap()
            .check()
            .unwrap();
        self.conn
            .warp_pointer(x11rb::NONE, window, 0, 0, 0, 0, 300, 150)
            .unwrap()
            .check()
            .unwrap();
        std::thread::sleep(Duration::from_millis(200));
        for keysym in keysyms {
            let keycode = self.keycode(*keysym);
            self.fake_key(true, keycode);
            std::thread::sleep(Duration::from_millis(30));
            self.fake_key(false, keycode);
            self.conn.flush().unwrap();
            std::thread::sleep(pause);
        }
    }
}

const XK_UP: u32 = 0xff52;
const XK_ESCAPE: u32 = 0xff1b;
const XK_RETURN: u32 = 0xff0d;
const XK_BACKSPACE: u32 = 0xff08;

/// Distinct colours and the spread of brightness: a blank (or one-colour) window has ~1 and 0.
fn image_variety(pixels: &[[u8; 3]]) -> (usize, f64) {
    let mut colours: Vec<u32> = pixels
        .iter()
        .map(|p| u32::from(p[0]) << 16 | u32::from(p[1]) << 8 | u32::from(p[2]))
        .collect();
    colours.sort_unstable();
    colours.dedup();
    let luma: Vec<f64> = pixels
        .iter()
        .map(|p| (f64::from(p[0]) + f64::from(p[1]) + f64::from(p[2])) / 3.0)
        .collect();
    let mean = luma.iter().sum::<f64>() / luma.len() as f64;
    let var = luma.iter().map(|l| (l - mean).powi(2)).sum::<f64>() / luma.len() as f64;
    (colours.len(), var.sqrt())
}

#[test]
fn ds4d_alone_opens_lift_with_the_keyboard_the_keys_move_the_robot_and_esc_quits() {
    let _serial = WINDOW_TESTS.lock().unwrap_or_else(|e| e.into_inner());
    let x = VirtualDisplay::start();
    let dir = scratch_dir("alone");
    let (child, client, (window, width, height)) = open_window(&[], &x, &dir, "ds4d: lift");
    assert_eq!((width, height), (1280, 720));
    // let it draw a few frames with the simulation running, then look at it
    std::thread::sleep(Duration::from_millis(1500));
    let pixels = client.capture(window, width, height);
    let (colours, spread) = image_variety(&pixels);
    assert!(
        colours > 500 && spread > 10.0,
        "the window looks blank: {colours} colours, brightness spread {spread:.1}"
    );
    // robosuite's keyboard map: each Up moves the goal 5 cm along -x; then Esc quits
    client.type_keys(window, &[XK_UP; 4], Duration::from_millis(120));
    std::thread::sleep(Duration::from_millis(1500));
    client.type_keys(window, &[XK_ESCAPE], Duration::from_millis(50));
    let (stdout, stderr) = exit_ok(child);
    assert!(!stderr.contains("panicked"), "{stderr}");
    // "N frames in S s (median F fps) at 1280x720 on ..." then the session's line
    assert!(stdout.contains("at 1280x720 on"), "{stdout}");
    assert!(stdout.contains("lift: "), "{stdout}");
    assert!(stdout.contains("with keyboard"), "{stdout}");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn gui_on_stack_runs_the_sim_and_keys_reach_the_keyboard_device() {
    let _serial = WINDOW_TESTS.lock().unwrap_or_else(|e| e.into_inner());
    let x = VirtualDisplay::start();
    let dir = scratch_dir("stack");
    let (child, client, (window, width, height)) = open_window(
        &[
            "gui", "--task", "stack", "--input", "keyboard", "--size", "640x360", "--frames",
            "100000", "--json",
        ],
        &x,
        &dir,
        "ds4d: stack",
    );
    std::thread::sleep(Duration::from_millis(1000));
    let before = client.capture(window, width, height);
    let (colours, spread) = image_variety(&before);
    assert!(
        colours > 300 && spread > 10.0,
        "{colours} colours, {spread:.1}"
    );
    client.type_keys(window, &[XK_UP; 4], Duration::from_millis(120));
    std::thread::sleep(Duration::from_millis(1500));
    let after = client.capture(window, width, height);
    let changed = before.iter().zip(&after).filter(|(a, b)| a != b).count();
    // Enter starts a demonstration, Backspace discards it: an attempt kept under /rejected
    client.type_keys(window, &[XK_RETURN], Duration::from_millis(600));
    client.type_keys(window, &[XK_UP], Duration::from_millis(600));
    client.type_keys(window, &[XK_BACKSPACE], Duration::from_millis(800));
    client.type_keys(window, &[XK_ESCAPE], Duration::from_millis(50));
    let (stdout, _) = exit_ok(child);
    let report = json(&stdout);
    let session = &report["session"];
    assert_eq!(session["task"], "stack");
    assert_eq!(session["input"], "keyboard");
    // every key reached the app (Enter, Backspace and Esc are also the overlay's)
    assert!(report["keys_forwarded"].as_u64().unwrap() >= 8, "{report}");
    assert_eq!(session["attempts_rejected"], 1, "{report}");
    assert_eq!(session["demos_written"], 0, "{report}");
    assert!(dir.join("demos.hdf5").is_file(), "the dataset was created");
    let frames = report["frames"].as_u64().unwrap();
    let seconds = report["seconds"].as_f64().unwrap();
    assert!(frames >= 10, "{report}");
    // the simulation ran in real time alongside: about 20 control steps per second
    let steps = session["control_steps"].as_f64().unwrap();
    assert!(
        steps > 0.8 * 20.0 * (seconds - 0.5),
        "{steps} steps in {seconds} s"
    );
    // the gripper moved along -x by centimetres: each of the 5 presses offsets the goal by 5 cm
    // from the current pose for one control step (robosuite's delta semantics), about 1.3 cm
    // of motion each
    let start = session["episode_start_gripper_m"][0].as_f64().unwrap();
    let end = session["gripper_m"][0].as_f64().unwrap();
    assert!(
        start - end > 0.03,
        "the gripper went from x {start:.3} to {end:.3} m"
    );
    // and the window shows it: a good part of the picture changed
    assert!(
        changed > before.len() / 100,
        "{changed} of {} pixels changed",
        before.len()
    );
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn gui_refuses_clearly_without_a_display_or_with_bad_arguments() {
    let dir = scratch_dir("refuse");
    // no display at all: a clear error, exit 2 (`view` is an alias of `gui`)
    for args in [
        &["gui", "--task", "lift", "--frames", "1"][..],
        &["view", "--task", "lift", "--frames", "1"][..],
    ] {
        let (code, _, stderr) = ds4d(args, None, &dir);
        assert_eq!(code, 2, "{stderr}");
        assert!(stderr.contains("cannot open a window"), "{stderr}");
        assert!(!stderr.contains("panicked"), "{stderr}");
    }
    // an unknown camera, input or scale is refused before a window opens
    let (code, _, stderr) = ds4d(&["gui", "--camera", "leftview"], None, &dir);
    assert_eq!(code, 2);
    assert!(stderr.contains("no camera 'leftview'"), "{stderr}");
    let (code, _, stderr) = ds4d(&["gui", "--input", "joystick"], None, &dir);
    assert_eq!(code, 2);
    assert!(stderr.contains("unknown input `joystick`"), "{stderr}");
    let (code, _, stderr) = ds4d(&["gui", "--scale", "0"], None, &dir);
    assert_eq!(code, 2);
    assert!(stderr.contains("--scale"), "{stderr}");
    // a study needs its operator id, and an mtm interface's backend must be usable
    std::fs::write(
        dir.join("m.toml"),
        "[study]\nname = \"m\"\ntrials_per_cell = 1\n[[operators]]\nid = \"P1\"\n\
         [[interfaces]]\nid = \"m\"\nkind = \"mtm\"\nteleop_config = \"r.toml\"\n\
         [[tasks]]\nname = \"lift\"\n",
    )
    .unwrap();
    std::fs::write(
        dir.join("r.toml"),
        "[backend]\nkind = \"replay\"\nreplay_file = \"gone.jsonl\"\n",
    )
    .unwrap();
    for (args, expected) in [
        (
            &["gui", "--study", "m.toml"][..],
            "--study needs --operator",
        ),
        (
            &["gui", "--study", "m.toml", "--operator", "P9"][..],
            "no operator 'P9' (it has P1)",
        ),
        (
            &["gui", "--study", "m.toml", "--operator", "P1"][..],
            "interfaces[0]: teleop_config: backend.replay_file",
        ),
    ] {
        let (code, _, stderr) = ds4d(args, None, &dir);
        assert_eq!(code, 2, "{stderr}");
        assert!(stderr.contains(expected), "{stderr}");
    }
    assert!(!dir.join("runs").exists(), "a refused study writes nothing");
    let _ = std::fs::remove_dir_all(&dir);
}

const XK_G: u32 = 0x0067;

#[test]
fn gui_walks_a_person_through_a_study_with_rests_and_writes_human_rows() {
    let _serial = WINDOW_TESTS.lock().unwrap_or_else(|e| e.into_inner());
    let x = VirtualDisplay::start();
    let dir = scratch_dir("study");
    // 1 operator, the keyboard, lift, 2 trials; a 1 s give-up and a rest before trial 2
    std::fs::write(
        dir.join("tiny.toml"),
        r#"
[study]
name = "tiny"
seed = 1
trials_per_cell = 2
give_up_after_secs = 1.0
[rest]
every_trials = 1
duration_secs = 30
[[operators]]
id = "P1"
[[interfaces]]
id = "keys"
kind = "keyboard"
[[tasks]]
name = "lift"
"#,
    )
    .unwrap();
    let (child, client, (window, _, _)) = open_window(
        &study_gui_args("tiny.toml"),
        &x,
        &dir,
        "ds4d: study tiny (P1)",
    );
    std::thread::sleep(Duration::from_millis(800));
    // trial 1: the first key press is the first motion; 1 s later the study gives it up
    client.type_keys(window, &[XK_UP], Duration::from_millis(1800));
    let csv = dir.join("out/trials.csv");
    assert_eq!(read_rows(&csv).len(), 1, "one row after the first give-up");
    // the rest break (30 s): Enter continues; trial 2 given up with G before any motion
    client.type_keys(window, &[XK_RETURN], Duration::from_millis(500));
    client.type_keys(window, &[XK_G], Duration::from_millis(800));
    client.type_keys(window, &[XK_ESCAPE], Duration::from_millis(50));
    let (stdout, _) = exit_ok(child);
    let report = json(&stdout);
    let study = &report["session"]["study"];
    assert_eq!(study["phase"], "done", "{report}");
    assert_eq!(study["trials_done"], 2, "{report}");
    assert_eq!(study["trials"], 2, "{report}");
    let rows = read_rows(&csv);
    assert_eq!(rows.len(), 2, "{rows:?}");
    for (k, row) in rows.iter().enumerate() {
        assert_eq!(row["operator_kind"], "human", "{rows:?}");
        assert_eq!(row["operator"], "P1");
        assert_eq!(row["interface"], "keys");
        assert_eq!(row["task"], "lift");
        assert_eq!(row["outcome"], "give-up");
        assert_eq!(row["trial"], (k + 1).to_string());
    }
    // trial 1 ran its 20 control steps (1 s at 20 Hz) from the first motion and is kept
    // under /rejected with its row; trial 2 never moved
    assert_eq!(rows[0]["control_steps"], "20", "{rows:?}");
    assert_eq!(
        rows[0]["demonstration"],
        "demos_lift.hdf5:/rejected/attempt_0"
    );
    assert_eq!(rows[1]["control_steps"], "0", "{rows:?}");
    // h5py: the attempt carries its trial's row, as `study simulate` stores it
    let python = Path::new(env!("CARGO_MANIFEST_DIR")).join(".venv/bin/python");
    let script = r#"
import h5py, json, sys
g = h5py.File(sys.argv[1], "r")["rejected/attempt_0"]
row = json.loads(g.attrs["study_trial_json"])
print(json.dumps({"kind": row["operator_kind"], "trial": row["trial"],
    "steps": int(g.attrs["num_samples"]), "active": float(g.attrs["study_active_time_s"]),
    "left_out": row["idle_steps_left_out"]}))
"#;
    let result = Command::new(&python)
        .arg("-c")
        .arg(script)
        .arg(dir.join("out/demos_lift.hdf5"))
        .output()
        .expect("the .venv python with h5py (scripts/install-deps.sh)");
    let stored = json(&String::from_utf8_lossy(&result.stdout));
    assert_eq!(stored["kind"], "human", "{stored}");
    assert_eq!(stored["trial"], 1, "{stored}");
    // the key press moved the arm; the second of stillness after it is idle (no-ops), left out
    // of the attempt as `study.record_idle_steps` (off) asks, and counted in its row
    let steps = stored["steps"].as_u64().unwrap();
    let left_out = stored["left_out"].as_u64().unwrap();
    assert_eq!(steps + left_out, 20, "{stored}");
    assert!(left_out >= 15, "{stored}");
    assert_eq!(stored["active"], 1.0, "{stored}");
    // and the report works on the output
    let (code, stdout, stderr) = ds4d(&["study", "report", "out"], None, &dir);
    assert_eq!(code, 0, "{stdout}{stderr}");
    assert!(stdout.contains("2 trials"), "{stdout}");
    assert!(dir.join("out/report.md").is_file());
    let _ = std::fs::remove_dir_all(&dir);
}

/// `ds4d study simulate` writes each trial's master stream in the replay format: played back
/// through the window's replay backend, the same trial runs again in real time, from the
/// operator window's study walk-through.
#[test]
fn gui_runs_an_mtm_study_trial_from_a_master_stream_to_held_success_with_master_metrics() {
    let _serial = WINDOW_TESTS.lock().unwrap_or_else(|e| e.into_inner());
    let x = VirtualDisplay::start();
    let dir = scratch_dir("mtm-study");
    let study = |teleop_config: &str| {
        format!(
            "[study]\nname = \"mtm-window\"\nseed = 7\ntrials_per_cell = 1\n\
             give_up_after_secs = 20.0\n[[operators]]\nid = \"P1\"\n[[interfaces]]\n\
             id = \"mtm\"\nkind = \"mtm\"\nmaster_rate_hz = 200.0\n{teleop_config}\n\
             [[tasks]]\nname = \"lift\"\n"
        )
    };
    std::fs::write(dir.join("sim.toml"), study("")).unwrap();
    let (code, stdout, stderr) = ds4d(
        &["study", "simulate", "--config", "sim.toml", "--out", "sim"],
        None,
        &dir,
    );
    assert_eq!(code, 0, "{stdout}{stderr}");
    let simulated = read_rows(&dir.join("sim/trials.csv"));
    assert_eq!(simulated.len(), 1);
    let simulated = &simulated[0];
    assert_eq!(simulated["outcome"], "success", "{simulated:?}");
    // the window's study: the same trial (same seed, same layout), its master from the stream
    std::fs::write(
        dir.join("win.toml"),
        study("teleop_config = \"replay.toml\""),
    )
    .unwrap();
    std::fs::write(
        dir.join("replay.toml"),
        "[backend]\nkind = \"replay\"\nreplay_file = \"sim/inputs/0000_P1_mtm_lift_1.jsonl\"\n",
    )
    .unwrap();
    let (child, client, (window, _, _)) = open_window(
        &study_gui_args("win.toml"),
        &x,
        &dir,
        "ds4d: study mtm-window (P1)",
    );
    let csv = dir.join("out/trials.csv");
    let deadline = Instant::now() + Duration::from_secs(40);
    while !csv.exists() && Instant::now() < deadline {
        std::thread::sleep(Duration::from_millis(200));
    }
    client.type_keys(window, &[XK_ESCAPE], Duration::from_millis(50));
    let (stdout, _) = exit_ok(child);
    let report = json(&stdout);
    assert_eq!(report["session"]["study"]["phase"], "done", "{report}");
    assert_eq!(report["session"]["study"]["successes"], 1, "{report}");
    let rows = read_rows(&csv);
    assert_eq!(rows.len(), 1, "{rows:?}");
    let row = &rows[0];
    let number = |row: &std::collections::HashMap<String, String>, key: &str| -> f64 {
        row[key]
            .parse()
            .unwrap_or_else(|_| panic!("{key}: {row:?}"))
    };
    eprintln!(
        "window: completion {} s, master path {} m, clutches {}; simulated: {} s, {} m, {}",
        row["completion_time_s"],
        row["master_path_m"],
        row["clutch_count"],
        simulated["completion_time_s"],
        simulated["master_path_m"],
        simulated["clutch_count"]
    );
    assert_eq!(row["operator_kind"], "human");
    assert_eq!(row["interface_kind"], "mtm");
    assert_eq!(row["outcome"], "success", "{row:?}");
    assert_eq!(row["demonstration"], "demos_lift.hdf5:/data/demo_0");
    // recording began by the master's first motion (at it, or, when the window's start-up
    // stalled the first step, within that step), and the metrics come from its stream
    assert!(
        number(row, "first_motion_s") <= number(simulated, "first_motion_s") + 0.06,
        "{row:?}"
    );
    assert_eq!(row["clutch_count"], simulated["clutch_count"], "{row:?}");
    assert!(
        number(row, "clutch_count") >= 1.0,
        "the simulated operator clutches"
    );
    let completion = number(row, "completion_time_s");
    let simulated_completion = number(simulated, "completion_time_s");
    assert!(
        (completion - simulated_completion).abs() < 0.6,
        "{completion} s in the window, {simulated_completion} s simulated"
    );
    let path = number(row, "master_path_m");
    let simulated_path = number(simulated, "master_path_m");
    assert!(
        (path - simulated_path).abs() < 0.15 * simulated_path,
        "master path {path} m in the window, {simulated_path} m simulated"
    );
    // h5py: the demonstration holds the master's stream (every accepted sample, 200 Hz)
    let python = Path::new(env!("CARGO_MANIFEST_DIR")).join(".venv/bin/python");
    let script = r#"
import h5py, json, sys
g = h5py.File(sys.argv[1], "r")["data/demo_0"]
s = g["input_stream"]
print(json.dumps({"columns": json.loads(s.attrs["columns"]), "rows": s.shape[0],
    "clutch_max": float(s[:, 5].max()), "t_end": float(s[-1, 0]),
    "steps": int(g.attrs["num_samples"])}))
"#;
    let result = Command::new(&python)
        .arg("-c")
        .arg(script)
        .arg(dir.join("out/demos_lift.hdf5"))
        .output()
        .expect("the .venv python with h5py (scripts/install-deps.sh)");
    let stored = json(&String::from_utf8_lossy(&result.stdout));
    assert_eq!(
        stored["columns"],
        serde_json::json!([
            "t_s",
            "x_m",
            "y_m",
            "z_m",
            "gripper_rad",
            "clutch",
            "present"
        ])
    );
    let steps = stored["steps"].as_f64().unwrap();
    let rows = stored["rows"].as_f64().unwrap();
    // poses at 200 Hz over the demonstration's steps at 20 Hz (gripper and pedal rows too)
    assert!(rows >= 10.0 * steps * 0.9, "{stored}");
    assert_eq!(stored["clutch_max"], 1.0, "{stored}");
    // idle steps (clutched throughout, no-ops) are left out of both demonstrations, as
    // `study.record_idle_steps` (off) asks, and counted in the trial's row
    let idle_script = r#"
import h5py, json, sys
out = []
for path in sys.argv[1:]:
    g = h5py.File(path, "r")["data/demo_0"]
    row = json.loads(g.attrs["study_trial_json"])
    out.append({"left_out": row["idle_steps_left_out"], "steps": int(g.attrs["num_samples"])})
print(json.dumps(out))
"#;
    let simulated_file = dir.join("sim").join(
        simulated["demonstration"]
            .split(':')
            .next()
            .expect("file:group"),
    );
    let result = Command::new(&python)
        .arg("-c")
        .arg(idle_script)
        .arg(dir.join("out/demos_lift.hdf5"))
        .arg(&simulated_file)
        .output()
        .unwrap();
    let idle = json(&String::from_utf8_lossy(&result.stdout));
    eprintln!("idle steps left out (window, simulated): {idle}");
    let window_left_out = idle[0]["left_out"].as_f64().unwrap();
    let simulated_left_out = idle[1]["left_out"].as_f64().unwrap();
    assert!(window_left_out >= 1.0, "{idle}");
    assert!(
        (window_left_out - simulated_left_out).abs() <= 0.2 * simulated_left_out + 3.0,
        "{idle}"
    );
    let _ = std::fs::remove_dir_all(&dir);
}

/// The rows of a trials.csv as column -> value maps.
fn read_rows(path: &Path) -> Vec<std::collections::HashMap<String, String>> {
    let text = std::fs::read_to_string(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().unwrap_or_default().split(',').collect();
    lines
        .map(|line| {
            header
                .iter()
                .zip(line.split(','))
                .map(|(h, v)| (h.to_string(), v.to_string()))
                .collect()
        })
        .collect()
}

//! The web input (phone / VR controller) against hostile and careless clients: a real
//! WebSocket client (Python's `websockets`, trusting the server's certificate) asks without the
//! pairing token, with a wrong one, from another Origin and Host, as a second client while one
//! controls; on the controlling connection it sends malformed, binary, NaN, non-unit and jumping
//! samples, a flood and an oversized message. Each is refused and counted by kind, the robot's
//! goal holds still (every good sample is the same pose), and the server keeps serving the next
//! client. The certificate is made by the first start and reused by the second.

use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use ds4d::spatial::Se3;
use ds4d::teleop::{Teleop, TeleopConfig, TeleopState, WebDevice};
use nalgebra::{Matrix3, Vector3};

fn web_config(cert_dir: &std::path::Path) -> TeleopConfig {
    let mut config = TeleopConfig::for_web(WebDevice::Vr);
    config.backend.web.bind = "127.0.0.1:0".into();
    config.backend.web.cert_dir = cert_dir.to_string_lossy().into_owned();
    config
}

#[test]
fn web_input_refuses_and_counts_bad_clients_and_keeps_serving() {
    let cert_dir = std::env::temp_dir().join(format!("ds4d-web-refusals-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&cert_dir);
    let config = web_config(&cert_dir);

    // the certificate: made once, then reused with the same key
    let first = Teleop::open(&config).expect("the web input opens");
    let made = first.device().pairing().expect("pairing").clone();
    drop(first);
    let mut teleop = Teleop::open(&config).unwrap();
    let pairing = teleop.device().pairing().unwrap().clone();
    assert!(
        made.certificate_made,
        "the first start makes the certificate"
    );
    assert!(!pairing.certificate_made, "the second reuses it");
    assert_eq!(pairing.certificate_sha256, made.certificate_sha256);
    assert_ne!(pairing.token, made.token, "a new token at each start");
    assert!(
        pairing.url.starts_with("https://127.0.0.1:"),
        "{}",
        pairing.url
    );
    assert!(pairing.qr_width >= 21 && pairing.qr_modules.len() == pairing.qr_width.pow(2));
    let cert = pairing.certificate_path.clone().unwrap();

    let python = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join(".venv/bin/python");
    let mut peer = Command::new(&python)
        .arg(std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/peers/web_attacker.py"))
        .arg(&pairing.url)
        .arg(&cert)
        .stdout(Stdio::piped())
        .spawn()
        .expect("the project venv's python with websockets (scripts/install-deps.sh)");

    // an ideal robot that goes where the goal says, updated at the physics rate
    let mut robot = Se3::new(
        Matrix3::from_diagonal(&Vector3::new(1.0, -1.0, -1.0)),
        Vector3::new(0.0, 0.0, 1.0),
    );
    let mut held_at: Option<Vector3<f64>> = None;
    let mut max_motion_m: f64 = 0.0;
    let mut following_steps = 0u64;
    let deadline = Instant::now() + Duration::from_secs(60);
    while Instant::now() < deadline {
        let out = teleop.update(Instant::now(), &robot);
        robot = out.world_from_gripper_goal;
        if out.state == TeleopState::Following {
            following_steps += 1;
            let at = *held_at.get_or_insert(robot.translation);
            max_motion_m = max_motion_m.max((robot.translation - at).norm());
        }
        if matches!(peer.try_wait(), Ok(Some(_))) {
            break;
        }
        std::thread::sleep(Duration::from_millis(2));
    }
    // a peer that has not finished by the deadline (a stalled connection) is killed, so that
    // the test fails with the reason instead of waiting on it forever
    let finished = matches!(peer.try_wait(), Ok(Some(_)));
    if !finished {
        let _ = peer.kill();
    }
    let output = peer.wait_with_output().unwrap();
    assert!(
        finished,
        "the peer did not finish within 60 s and was killed (its stderr is above); \
         following steps {following_steps}"
    );
    assert!(output.status.success(), "the peer failed");
    let sent: serde_json::Value = serde_json::from_slice(&output.stdout).expect("its summary");
    std::thread::sleep(Duration::from_millis(100));
    let status = teleop.status(Instant::now());
    let c = status.counters;
    println!("peer: {sent}");
    println!("refused: {:?}; counters: {c:?}", status.refused);
    println!("following steps {following_steps}, the goal moved at most {max_motion_m:.2e} m");

    // the page and the handshake: refused with the right status, counted by kind
    assert_eq!(sent["http"]["no_token"], 403);
    assert_eq!(sent["http"]["wrong_token"], 403);
    assert_eq!(sent["http"]["other_host"], 421);
    assert_eq!(sent["http"]["page"], 200);
    assert!(sent["http"]["page_has_websocket"].as_bool().unwrap());
    assert!(
        sent["http"]["page_csp"]
            .as_str()
            .unwrap()
            .contains("default-src 'none'")
    );
    assert_eq!(sent["http"]["unknown_path"], 404);
    assert_eq!(sent["ws"]["no_token"], 403);
    assert_eq!(sent["ws"]["other_origin"], 403);
    assert_eq!(sent["ws"]["second_client"], 409);
    assert_eq!(sent["ws"]["oversized_close_code"], 1009);
    // a refused request (the page, the handshake) gets its answer and then the connection ends
    for route in ["http", "ws"] {
        assert_eq!(sent[route]["refused_closes"]["status"], 403, "{route}");
        assert_eq!(
            sent[route]["refused_closes"]["closed"], true,
            "{route}: the server kept a refused client's connection open"
        );
    }
    // as do the answers no handler of ds4d's writes: the router's 404, the query's rejection
    for (answer, code) in [("not_found_closes", 404), ("bad_query_closes", 400)] {
        assert_eq!(sent["http"][answer]["status"], code, "{answer}");
        assert_eq!(
            sent["http"][answer]["closed"], true,
            "{answer}: the server kept the connection open"
        );
    }
    let refused = |why: &str| status.refused.get(why).copied().unwrap_or(0);
    assert_eq!(refused("token"), 5, "{:?}", status.refused);
    assert_eq!(refused("host"), 1);
    assert_eq!(refused("origin"), 1);
    assert_eq!(refused("busy"), 1);
    assert_eq!(refused("binary"), 1);
    assert_eq!(refused("oversized"), 1);
    assert_eq!(refused("tls"), 0);

    // the flood: beyond the rate bound (250 a second, bursts of 62) dropped and counted; every
    // good sample that got through was accepted, none lost
    let flood = sent["flood"]["sent"].as_u64().unwrap();
    let flood_secs = sent["flood"]["seconds"].as_f64().unwrap();
    let allowed_max = 62 + (250.0 * flood_secs).ceil() as u64 + 1;
    let rate_refused = refused("rate");
    assert!(
        rate_refused + allowed_max >= flood && rate_refused < flood,
        "{rate_refused} of {flood} refused in {flood_secs:.3} s"
    );
    let good = sent["good"].as_u64().unwrap();
    assert_eq!(c.poses_accepted, good + flood - rate_refused);
    assert_eq!(
        c.rejected_malformed,
        sent["bad"]["malformed"].as_u64().unwrap()
    );
    assert_eq!(
        c.rejected_non_finite,
        sent["bad"]["non_finite"].as_u64().unwrap()
    );
    assert_eq!(
        c.rejected_not_orthonormal,
        sent["bad"]["not_unit"].as_u64().unwrap()
    );
    assert_eq!(c.rejected_jump, sent["bad"]["jump"].as_u64().unwrap());
    assert_eq!(c.relocations, 0);
    assert_eq!(c.lost_in_queue, 0);
    assert_eq!(c.connects, 2, "the controlling client and the one after it");
    assert_eq!(
        sent["ws"]["status_after"]["accepted"].as_u64(),
        Some(c.poses_accepted),
        "the next client is served and told what was accepted"
    );

    // the robot held: followed the one good pose, never a bad one
    assert!(following_steps > 100, "{following_steps}");
    assert!(max_motion_m < 1e-6, "the goal moved {max_motion_m} m");
    assert!(!status.connected, "the last client left");
    assert!(
        !std::path::Path::new("/tmp/ds4d-web-pwned").exists(),
        "a message ran a command"
    );
    drop(teleop);
    let _ = std::fs::remove_dir_all(&cert_dir);
}

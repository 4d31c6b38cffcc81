//! `ds4d bench web`: the phone / VR input's latency from the browser's send to the physics
//! substep that applies the sample, at XR frame rates, over loopback. A real Chromium
//! (tests/peers/webxr_browser.py, a scripted XR device moving on a circle) streams to the web
//! backend of a wall-clock Lift session; the page stamps each sample with the Unix clock, which
//! on one machine is the simulation's clock too.

use std::path::Path;
use std::process::{Command, Stdio};
use std::time::Duration;

use serde::Serialize;

use crate::operate::{OperateConfig, OperatorInput, Percentiles, Session};
use crate::teleop::{Teleop, TeleopConfig, WebDevice};

/// One XR rate's figures.
#[derive(Clone, Debug, Serialize)]
pub struct RateReport {
    pub xr_rate_hz: f64,
    /// Accepted samples per second (median of the session's readings).
    pub message_rate_hz: f64,
    pub samples: u64,
    /// The page's send -> the substep that applied the sample (ms).
    pub sent_to_substep_ms: Percentiles,
    /// ds4d's receive -> that substep (ms): the wait for the next 2 ms substep.
    pub received_to_substep_ms: Percentiles,
    pub rejected: u64,
}

#[derive(Clone, Debug, Serialize)]
pub struct WebReport {
    pub browser: String,
    pub session_secs: f64,
    pub rates: Vec<RateReport>,
    /// The target: p99 of send -> substep under this on loopback (ms).
    pub target_p99_ms: f64,
}

impl WebReport {
    pub fn to_text(&self) -> String {
        let mut text = format!(
            "web input latency over loopback ({}, a scripted XR device, {:.0} s a rate; target p99 < {} ms)\n",
            self.browser, self.session_secs, self.target_p99_ms
        );
        text += "  XR rate | accepted | samples | send -> substep median / p99 / max | receive -> substep median / p99\n";
        for r in &self.rates {
            text += &format!(
                "  {:5.0} Hz | {:6.1} Hz | {:7} | {:6.3} / {:6.3} / {:6.3} ms {} | {:6.3} / {:6.3} ms\n",
                r.xr_rate_hz,
                r.message_rate_hz,
                r.samples,
                r.sent_to_substep_ms.median,
                r.sent_to_substep_ms.p99,
                r.sent_to_substep_ms.max,
                if r.sent_to_substep_ms.p99 < self.target_p99_ms {
                    "(met)"
                } else {
                    "(MISSED)"
                },
                r.received_to_substep_ms.median,
                r.received_to_substep_ms.p99,
            );
        }
        text
    }
}

/// Runs a session per rate: the browser `driver` (python3 script) for `session_secs`.
pub fn run(driver: &Path, rates_hz: &[f64], session_secs: f64) -> anyhow::Result<WebReport> {
    anyhow::ensure!(
        driver.is_file(),
        "the browser driver {} is not there (run from the source tree, or pass --driver)",
        driver.display()
    );
    let scratch = std::env::temp_dir().join(format!("ds4d-bench-web-{}", std::process::id()));
    let mut rates = Vec::new();
    let mut browser = String::new();
    for &rate in rates_hz {
        let mut config = TeleopConfig::for_web(WebDevice::Vr);
        config.backend.web.bind = "127.0.0.1:0".into();
        config.backend.web.cert_dir = scratch.join("tls").to_string_lossy().into_owned();
        let teleop = Teleop::open(&config)?;
        let pairing = teleop
            .device()
            .pairing()
            .ok_or_else(|| anyhow::anyhow!("the web input has no pairing"))?
            .clone();
        let env = crate::env::Env::new(
            crate::tasks::load_builtin("lift")?,
            crate::env::EnvConfig::default(),
            0,
        )?;
        let mut session = Session::new(
            env,
            OperatorInput::Master(teleop),
            &OperateConfig::default(),
        )?;
        let mut child = Command::new("python3")
            .arg(driver)
            .arg(&pairing.url)
            .arg("--cert-spki-hash")
            .arg(pairing.certificate_spki_sha256_base64.unwrap_or_default())
            .args(["--seconds", &session_secs.to_string()])
            .args(["--rate-hz", &rate.to_string()])
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .map_err(|e| anyhow::anyhow!("python3 {}: {e}", driver.display()))?;
        // until the driver ends (at most a minute past its session)
        session.run_for(Duration::from_secs_f64(session_secs + 60.0), |_, _| {
            matches!(child.try_wait(), Ok(Some(_)))
        })?;
        let output = child.wait_with_output()?;
        anyhow::ensure!(
            output.status.success(),
            "the browser driver failed: {}",
            String::from_utf8_lossy(&output.stderr)
        );
        if let Ok(sent) = serde_json::from_slice::<serde_json::Value>(&output.stdout) {
            browser = sent["chromium_version"].as_str().unwrap_or("").to_string();
        }
        let s = session.summary();
        rates.push(RateReport {
            xr_rate_hz: rate,
            message_rate_hz: s.message_rate_hz,
            samples: s.samples.applied,
            sent_to_substep_ms: s.sent_sample_latency_ms,
            received_to_substep_ms: s.newest_sample_latency_ms,
            rejected: s.samples.rejected,
        });
    }
    let _ = std::fs::remove_dir_all(&scratch);
    Ok(WebReport {
        browser,
        session_secs,
        rates,
        target_p99_ms: 5.0,
    })
}

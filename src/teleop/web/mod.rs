//! The `web` backend: a phone or a VR controller as the master, through WebXR in the device's
//! browser. One page (`page.html`, inside the binary) and one WebSocket, served over HTTPS with
//! a self-signed certificate made once (`tls`), behind a pairing token made at each start.
//!
//! - `protocol`: the page's messages and the conversion of an XR device's samples into the
//!   master's raw input (pure; the simulated phone / VR operators use it too).
//! - `server` (feature `web`): `WebMaster`, the `MasterDevice` (axum + rustls in a thread named
//!   `teleop-web`).
//! - `tls` (feature `web`): the certificate.

pub mod protocol;
#[cfg(feature = "web")]
mod server;
#[cfg(feature = "web")]
pub mod tls;

#[cfg(feature = "web")]
pub use server::WebMaster;

use serde::Serialize;

use crate::teleop::config::WebDevice;

/// What a person needs to pair a device: the URL (with the token), its QR code, and the
/// certificate's fingerprint to compare with what the browser shows.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Pairing {
    /// What the phone or headset opens: the page, with the pairing token.
    pub url: String,
    /// The token, made at each start (128 random bits, hex).
    pub token: String,
    pub device: WebDevice,
    /// SHA-256 of the server's certificate, colon-separated hex (None over plain HTTP).
    pub certificate_sha256: Option<String>,
    /// base64 SHA-256 of the certificate's public key (Chromium's
    /// `--ignore-certificate-errors-spki-list`).
    pub certificate_spki_sha256_base64: Option<String>,
    /// The certificate file (install it as trusted on the device to avoid the warning).
    pub certificate_path: Option<std::path::PathBuf>,
    /// The certificate was made by this start (false: reused).
    pub certificate_made: bool,
    /// The URL as a QR code, `qr_width` x `qr_width` modules, row-major, true = dark (no quiet
    /// zone); empty if the URL does not fit one.
    #[serde(skip)]
    pub qr_modules: Vec<bool>,
    #[serde(skip)]
    pub qr_width: usize,
}

impl Pairing {
    #[cfg(feature = "web")]
    fn new(url: String, token: String, device: WebDevice, tls: Option<&tls::Certificate>) -> Self {
        let (qr_modules, qr_width) = match qrcode::QrCode::new(url.as_bytes()) {
            Ok(code) => {
                let width = code.width();
                let modules = code
                    .to_colors()
                    .into_iter()
                    .map(|c| c == qrcode::Color::Dark)
                    .collect();
                (modules, width)
            }
            Err(_) => (Vec::new(), 0),
        };
        Self {
            url,
            token,
            device,
            certificate_sha256: tls.map(|c| c.sha256_hex.clone()),
            certificate_spki_sha256_base64: tls.map(|c| c.spki_sha256_base64.clone()),
            certificate_path: tls.map(|c| c.cert_path.clone()),
            certificate_made: tls.is_some_and(|c| c.made),
            qr_modules,
            qr_width,
        }
    }

    /// The QR code for a terminal (see [`qr_text`]).
    pub fn qr_text(&self) -> String {
        qr_text(self.qr_width, &self.qr_modules)
    }
}

/// A QR code for a terminal: two module rows per text line (half blocks) with a quiet zone of
/// 2 modules; light modules are drawn as blocks, so it reads on a dark terminal (scanners take
/// the inverted code on a light one too). `modules`: `width` x `width`, row-major, true = dark.
pub fn qr_text(width: usize, modules: &[bool]) -> String {
    if width == 0 || modules.len() != width * width {
        return String::new();
    }
    let w = width as isize;
    let dark = |row: isize, column: isize| {
        (0..w).contains(&row) && (0..w).contains(&column) && modules[(row * w + column) as usize]
    };
    let quiet = 2isize;
    let mut text = String::new();
    let mut row = -quiet;
    while row < w + quiet {
        for column in -quiet..w + quiet {
            text.push(match (!dark(row, column), !dark(row + 1, column)) {
                (true, true) => '\u{2588}',
                (true, false) => '\u{2580}',
                (false, true) => '\u{2584}',
                (false, false) => ' ',
            });
        }
        text.push('\n');
        row += 2;
    }
    text
}

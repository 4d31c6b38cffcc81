//! The web input's server: axum (hyper) on a tokio runtime in one thread named `teleop-web`,
//! over rustls or plain HTTP. Two routes: `GET /?token=` the page, `GET /ws?token=` the
//! WebSocket. Every request must name this machine (the Host header: no DNS rebinding) and carry
//! the start's pairing token; the WebSocket also the page's own Origin, and only one client
//! controls at a time. Messages are bounded in size (longer: refused, the connection closed) and
//! rate (beyond it: dropped); each refusal is counted on the link (`LinkStatus::refused`) and
//! ends its connection (`Connection: close`: a refused client holds nothing open), and every
//! sample goes through the link's validation like an MTM's.

use std::net::SocketAddr;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use axum::Router;
use axum::extract::connect_info::Connected;
use axum::extract::ws::{CloseFrame, Message, WebSocket, WebSocketUpgrade};
use axum::extract::{ConnectInfo, Query, State};
use axum::http::{HeaderMap, HeaderValue, StatusCode, header};
use axum::response::{IntoResponse, Response};
use axum::routing::get;
use axum::serve::{IncomingStream, Listener};
use tokio::io::{AsyncRead, AsyncWrite};
use tokio::net::{TcpListener, TcpStream};
use tokio_rustls::TlsAcceptor;
use tokio_rustls::server::TlsStream;

use super::Pairing;
use super::protocol::{ClientMessage, Malformed, XrInput, parse_message};
use crate::teleop::config::{MappingConfig, TeleopConfig, WebConfig, WebDevice};
use crate::teleop::device::{DeviceError, MasterDevice};
use crate::teleop::input::InputLink;

/// The page, with `{{DEVICE}}` and `{{WS_PATH}}` filled in per request.
const PAGE: &str = include_str!("page.html");
const WS_PATH: &str = "/ws";
const HANDSHAKE_TIMEOUT: Duration = Duration::from_secs(10);
/// Handshakes in flight at once (more wait in the listener's backlog).
const MAX_HANDSHAKES: usize = 16;

/// What every request handler shares.
struct Shared {
    link: Arc<InputLink>,
    token: String,
    device: WebDevice,
    /// `https` or `http`.
    scheme: &'static str,
    /// Host header values that name this server (`127.0.0.1:PORT`, `localhost:PORT`, ...).
    allowed_hosts: Vec<String>,
    mapping: MappingConfig,
    max_message_bytes: usize,
    max_rate_hz: f64,
    /// A client is controlling.
    busy: AtomicBool,
}

/// The phone or VR controller as the master.
pub struct WebMaster {
    link: Arc<InputLink>,
    pairing: Pairing,
    local_addr: SocketAddr,
    stop: Option<tokio::sync::oneshot::Sender<()>>,
    thread: Option<JoinHandle<()>>,
}

impl std::fmt::Debug for WebMaster {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("WebMaster")
            .field("local_addr", &self.local_addr)
            .field("device", &self.pairing.device)
            .finish()
    }
}

/// 128 random bits as hex (rand's thread generator is a CSPRNG seeded by the OS).
fn new_token() -> String {
    let bytes: [u8; 16] = rand::random();
    bytes.iter().map(|b| format!("{b:02x}")).collect()
}

/// Compares in time independent of where the strings differ.
fn same_secret(a: &str, b: &str) -> bool {
    a.len() == b.len()
        && a.bytes()
            .zip(b.bytes())
            .fold(0u8, |acc, (x, y)| acc | (x ^ y))
            == 0
}

/// The host the device opens: `public_host`, else the bound address, else (bound to every
/// interface) the address of this machine's default route (found without sending anything).
fn public_host(web: &WebConfig, local: SocketAddr) -> String {
    if !web.public_host.is_empty() {
        return web.public_host.clone();
    }
    if !local.ip().is_unspecified() {
        return local.ip().to_string();
    }
    std::net::UdpSocket::bind("0.0.0.0:0")
        .and_then(|s| {
            s.connect("192.0.2.1:9")?;
            s.local_addr()
        })
        .map(|a| a.ip().to_string())
        .unwrap_or_else(|_| "127.0.0.1".into())
}

fn host_port(host: &str, port: u16) -> String {
    if host.contains(':') && !host.starts_with('[') {
        format!("[{host}]:{port}")
    } else {
        format!("{host}:{port}")
    }
}

impl WebMaster {
    /// Binds `backend.web.bind` (port 0 picks a free one), makes (or reuses) the certificate,
    /// a new pairing token, and starts serving.
    pub fn open(config: &TeleopConfig, link: Arc<InputLink>) -> Result<Self, DeviceError> {
        let web = &config.backend.web;
        let bind = web.bind_addr()?;
        let listener = std::net::TcpListener::bind(bind)
            .map_err(|e| DeviceError::Backend(format!("backend.web.bind {bind}: {e}")))?;
        listener.set_nonblocking(true)?;
        let local_addr = listener.local_addr()?;
        let host = public_host(web, local_addr);
        let port = local_addr.port();
        let mut hosts = vec![
            host.clone(),
            "localhost".into(),
            "127.0.0.1".into(),
            "::1".into(),
        ];
        if !local_addr.ip().is_unspecified() {
            hosts.push(local_addr.ip().to_string());
        }
        hosts.dedup();
        let (scheme, tls, certificate) = if web.tls {
            let dir = if web.cert_dir.is_empty() {
                super::tls::default_dir().ok_or_else(|| {
                    DeviceError::Backend(
                        "no config directory for the certificate (set HOME, XDG_CONFIG_HOME or \
                         backend.web.cert_dir)"
                            .into(),
                    )
                })?
            } else {
                std::path::PathBuf::from(&web.cert_dir)
            };
            let certificate = super::tls::load_or_make(&dir, std::slice::from_ref(&host))
                .map_err(DeviceError::Backend)?;
            let server = super::tls::server_config(&certificate).map_err(DeviceError::Backend)?;
            ("https", Some(TlsAcceptor::from(server)), Some(certificate))
        } else {
            ("http", None, None)
        };
        let token = new_token();
        let url = format!("{scheme}://{}/?token={token}", host_port(&host, port));
        let pairing = Pairing::new(url, token.clone(), web.device, certificate.as_ref());
        let shared = Arc::new(Shared {
            link: link.clone(),
            token,
            device: web.device,
            scheme,
            allowed_hosts: hosts.iter().map(|h| host_port(h, port)).collect(),
            mapping: config.mapping.clone(),
            max_message_bytes: web.max_message_bytes,
            max_rate_hz: web.max_rate_hz,
            busy: AtomicBool::new(false),
        });
        let (stop_tx, stop_rx) = tokio::sync::oneshot::channel();
        let (started_tx, started) = std::sync::mpsc::channel();
        let thread = std::thread::Builder::new()
            .name("teleop-web".into())
            .spawn(move || {
                let runtime = match tokio::runtime::Builder::new_current_thread()
                    .enable_all()
                    .build()
                {
                    Ok(r) => r,
                    Err(e) => {
                        let _ = started_tx.send(Err(format!("the web server's runtime: {e}")));
                        return;
                    }
                };
                runtime.block_on(serve(listener, tls, shared, started_tx, stop_rx));
            })?;
        started
            .recv()
            .unwrap_or_else(|e| Err(format!("the web server thread: {e}")))
            .map_err(DeviceError::Backend)?;
        link.set_detail(format!(
            "serving {} on {local_addr}{}; waiting for a {} (open {scheme}://{}/ with the token)",
            web.device.xr_mode(),
            if local_addr.ip().is_loopback() {
                " (this machine only)"
            } else {
                ""
            },
            match web.device {
                WebDevice::Vr => "VR headset",
                WebDevice::Phone => "phone",
            },
            host_port(&host, port),
        ));
        Ok(Self {
            link,
            pairing,
            local_addr,
            stop: Some(stop_tx),
            thread: Some(thread),
        })
    }

    pub fn local_addr(&self) -> SocketAddr {
        self.local_addr
    }
}

impl MasterDevice for WebMaster {
    fn name(&self) -> &'static str {
        "web"
    }

    fn link(&self) -> &Arc<InputLink> {
        &self.link
    }

    fn pairing(&self) -> Option<&Pairing> {
        Some(&self.pairing)
    }
}

impl Drop for WebMaster {
    fn drop(&mut self) {
        if let Some(stop) = self.stop.take() {
            let _ = stop.send(());
        }
        if let Some(thread) = self.thread.take() {
            let _ = thread.join();
        }
    }
}

/// The peer's address, for the status line.
#[derive(Clone, Copy, Debug)]
struct PeerAddr(SocketAddr);

impl<Io: AsyncRead + AsyncWrite + Unpin + Send + 'static>
    Connected<IncomingStream<'_, Accepted<Io>>> for PeerAddr
{
    fn connect_info(stream: IncomingStream<'_, Accepted<Io>>) -> Self {
        PeerAddr(*stream.remote_addr())
    }
}

/// Connections an accepting task made ready (TLS handshakes side by side: a slow one holds no
/// other up), as axum's listener.
struct Accepted<Io> {
    incoming: tokio::sync::mpsc::Receiver<(Io, SocketAddr)>,
    local_addr: SocketAddr,
}

impl<Io: AsyncRead + AsyncWrite + Unpin + Send + 'static> Listener for Accepted<Io> {
    type Io = Io;
    type Addr = SocketAddr;

    async fn accept(&mut self) -> (Self::Io, Self::Addr) {
        match self.incoming.recv().await {
            Some(connection) => connection,
            // the accepting task ended (the server is stopping)
            None => std::future::pending().await,
        }
    }

    fn local_addr(&self) -> std::io::Result<SocketAddr> {
        Ok(self.local_addr)
    }
}

/// Accepts TCP connections (no Nagle: a sample leaves at once), and over TLS shakes hands
/// (bounded in number and time; a failed one is counted as refused "tls").
async fn accept_connections<Io: Send + 'static>(
    listener: TcpListener,
    handshake: impl Fn(TcpStream) -> std::pin::Pin<Box<dyn Future<Output = std::io::Result<Io>> + Send>>
    + Send
    + 'static,
    ready: tokio::sync::mpsc::Sender<(Io, SocketAddr)>,
    link: Arc<InputLink>,
) {
    let handshakes = Arc::new(tokio::sync::Semaphore::new(MAX_HANDSHAKES));
    loop {
        let Ok(permit) = handshakes.clone().acquire_owned().await else {
            return;
        };
        let (tcp, peer) = match listener.accept().await {
            Ok(c) => c,
            Err(e) => {
                tracing::debug!("web accept: {e}");
                tokio::time::sleep(Duration::from_millis(20)).await;
                continue;
            }
        };
        let _ = tcp.set_nodelay(true);
        let (shaking, ready, link) = (handshake(tcp), ready.clone(), link.clone());
        tokio::spawn(async move {
            let _permit = permit;
            match tokio::time::timeout(HANDSHAKE_TIMEOUT, shaking).await {
                Ok(Ok(io)) => {
                    let _ = ready.send((io, peer)).await;
                }
                Ok(Err(e)) => {
                    tracing::debug!("TLS handshake with {peer}: {e}");
                    link.note_refused("tls");
                }
                Err(_) => link.note_refused("tls"),
            }
        });
    }
}

async fn serve_accepted<Io: AsyncRead + AsyncWrite + Unpin + Send + 'static>(
    listener: TcpListener,
    local_addr: SocketAddr,
    handshake: impl Fn(TcpStream) -> std::pin::Pin<Box<dyn Future<Output = std::io::Result<Io>> + Send>>
    + Send
    + 'static,
    app: Router,
    link: Arc<InputLink>,
    stop: tokio::sync::oneshot::Receiver<()>,
) {
    let (ready_tx, ready_rx) = tokio::sync::mpsc::channel(MAX_HANDSHAKES);
    let accepting = tokio::spawn(accept_connections(listener, handshake, ready_tx, link));
    let listener = Accepted {
        incoming: ready_rx,
        local_addr,
    };
    let service = app.into_make_service_with_connect_info::<PeerAddr>();
    tokio::select! {
        result = axum::serve(listener, service).into_future() => {
            if let Err(e) = result {
                tracing::warn!("web server: {e}");
            }
        }
        _ = stop => {}
    }
    accepting.abort();
}

async fn serve(
    listener: std::net::TcpListener,
    tls: Option<TlsAcceptor>,
    shared: Arc<Shared>,
    started: std::sync::mpsc::Sender<Result<(), String>>,
    stop: tokio::sync::oneshot::Receiver<()>,
) {
    let listener = match TcpListener::from_std(listener).and_then(|l| {
        let local_addr = l.local_addr()?;
        Ok((l, local_addr))
    }) {
        Ok(l) => l,
        Err(e) => {
            let _ = started.send(Err(format!("the web listener: {e}")));
            return;
        }
    };
    let (listener, local_addr) = listener;
    let link = shared.link.clone();
    let app = Router::new()
        .route("/", get(page))
        .route(WS_PATH, get(websocket))
        .fallback(not_found)
        .layer(axum::middleware::map_response(close_refusals))
        .with_state(shared);
    let _ = started.send(Ok(()));
    match tls {
        Some(acceptor) => {
            let handshake = move |tcp: TcpStream| {
                let acceptor = acceptor.clone();
                Box::pin(async move { acceptor.accept(tcp).await })
                    as std::pin::Pin<
                        Box<dyn Future<Output = std::io::Result<TlsStream<TcpStream>>> + Send>,
                    >
            };
            serve_accepted(listener, local_addr, handshake, app, link, stop).await;
        }
        None => {
            let handshake = |tcp: TcpStream| {
                Box::pin(std::future::ready(Ok(tcp)))
                    as std::pin::Pin<Box<dyn Future<Output = std::io::Result<TcpStream>> + Send>>
            };
            serve_accepted(listener, local_addr, handshake, app, link, stop).await;
        }
    }
}

#[derive(serde::Deserialize)]
struct TokenQuery {
    token: Option<String>,
}

/// A refusal: counted, and a short plain-text answer after which the server closes the
/// connection.
fn refuse(shared: &Shared, reason: &'static str, status: StatusCode, text: &str) -> Response {
    shared.link.note_refused(reason);
    (
        status,
        [(header::CACHE_CONTROL, "no-store")],
        text.to_string(),
    )
        .into_response()
}

/// Every answer that refuses (a 4xx or 5xx: `refuse`'s, the 404, an extractor's rejection such
/// as a malformed query or a bad upgrade) carries `Connection: close`: hyper closes the
/// connection once it is written (TLS close_notify, then FIN), rather than keep it open for a
/// next request. A client refused at a WebSocket handshake otherwise waits on a connection
/// nobody will use again (websockets' sync client can block in a TLS read there until the
/// server closes it). A layer on the whole router, so a refusal added later closes too.
async fn close_refusals(mut response: Response) -> Response {
    let status = response.status();
    if status.is_client_error() || status.is_server_error() {
        response
            .headers_mut()
            .insert(header::CONNECTION, HeaderValue::from_static("close"));
    }
    response
}

/// The Host and token checks every route makes; the Host the request named.
fn check<'h>(
    shared: &Shared,
    headers: &'h HeaderMap,
    query: &TokenQuery,
) -> Result<&'h str, Response> {
    let host = headers
        .get(header::HOST)
        .and_then(|h| h.to_str().ok())
        .unwrap_or("");
    if !shared
        .allowed_hosts
        .iter()
        .any(|a| a.eq_ignore_ascii_case(host))
    {
        return Err(refuse(
            shared,
            "host",
            StatusCode::MISDIRECTED_REQUEST,
            "this server answers only to its own address (set backend.web.public_host)\n",
        ));
    }
    match &query.token {
        Some(token) if same_secret(token, &shared.token) => Ok(host),
        _ => Err(refuse(
            shared,
            "token",
            StatusCode::FORBIDDEN,
            "pairing token missing or wrong: open the URL ds4d shows (it changes at every start)\n",
        )),
    }
}

async fn page(
    State(shared): State<Arc<Shared>>,
    headers: HeaderMap,
    Query(query): Query<TokenQuery>,
) -> Response {
    if let Err(refused) = check(&shared, &headers, &query) {
        return refused;
    }
    let body = PAGE
        .replace("{{DEVICE}}", shared.device.name())
        .replace("{{WS_PATH}}", WS_PATH);
    let mut response = (StatusCode::OK, body).into_response();
    let h = response.headers_mut();
    h.insert(
        header::CONTENT_TYPE,
        HeaderValue::from_static("text/html; charset=utf-8"),
    );
    h.insert(header::CACHE_CONTROL, HeaderValue::from_static("no-store"));
    // the token is in the URL: never send it on
    h.insert(
        header::REFERRER_POLICY,
        HeaderValue::from_static("no-referrer"),
    );
    h.insert(
        header::CONTENT_SECURITY_POLICY,
        HeaderValue::from_static(
            "default-src 'none'; script-src 'unsafe-inline'; style-src 'unsafe-inline'; \
             connect-src 'self'; img-src 'self' data:; base-uri 'none'; form-action 'none'; \
             frame-ancestors 'none'",
        ),
    );
    h.insert(
        header::X_CONTENT_TYPE_OPTIONS,
        HeaderValue::from_static("nosniff"),
    );
    response
}

async fn not_found() -> Response {
    (StatusCode::NOT_FOUND, "not found\n").into_response()
}

/// Releases the controlling slot when the client's connection ends (or never starts).
struct ClientSlot(Arc<Shared>);

impl Drop for ClientSlot {
    fn drop(&mut self) {
        self.0.busy.store(false, Ordering::Release);
    }
}

async fn websocket(
    State(shared): State<Arc<Shared>>,
    ConnectInfo(PeerAddr(peer)): ConnectInfo<PeerAddr>,
    headers: HeaderMap,
    Query(query): Query<TokenQuery>,
    upgrade: Result<WebSocketUpgrade, axum::extract::ws::rejection::WebSocketUpgradeRejection>,
) -> Response {
    let host = match check(&shared, &headers, &query) {
        Ok(host) => host,
        Err(refused) => return refused,
    };
    let origin = headers
        .get(header::ORIGIN)
        .and_then(|o| o.to_str().ok())
        .unwrap_or("");
    let own_origin = format!("{}://{host}", shared.scheme);
    if !origin.eq_ignore_ascii_case(&own_origin) {
        return refuse(
            &shared,
            "origin",
            StatusCode::FORBIDDEN,
            "only ds4d's own page may connect\n",
        );
    }
    let upgrade = match upgrade {
        Ok(u) => u,
        Err(rejection) => return rejection.into_response(),
    };
    if shared
        .busy
        .compare_exchange(false, true, Ordering::AcqRel, Ordering::Acquire)
        .is_err()
    {
        return refuse(
            &shared,
            "busy",
            StatusCode::CONFLICT,
            "another device is controlling the robot\n",
        );
    }
    let slot = ClientSlot(shared.clone());
    upgrade
        .max_message_size(shared.max_message_bytes)
        .max_frame_size(shared.max_message_bytes)
        .on_upgrade(move |socket| client(socket, slot, peer))
}

/// Allows `rate_hz` messages a second with bursts of a quarter second's worth.
struct RateLimit {
    tokens: f64,
    capacity: f64,
    rate_hz: f64,
    last: Instant,
}

impl RateLimit {
    fn new(rate_hz: f64, now: Instant) -> Self {
        let capacity = (rate_hz / 4.0).max(8.0);
        Self {
            tokens: capacity,
            capacity,
            rate_hz,
            last: now,
        }
    }

    fn allow(&mut self, now: Instant) -> bool {
        let elapsed = now.saturating_duration_since(self.last).as_secs_f64();
        self.last = now;
        self.tokens = (self.tokens + elapsed * self.rate_hz).min(self.capacity);
        if self.tokens >= 1.0 {
            self.tokens -= 1.0;
            true
        } else {
            false
        }
    }
}

fn is_oversized(error: &axum::Error) -> bool {
    let mut source: Option<&(dyn std::error::Error + 'static)> = Some(error);
    while let Some(e) = source {
        if let Some(tungstenite::Error::Capacity(_)) = e.downcast_ref::<tungstenite::Error>() {
            return true;
        }
        source = e.source();
    }
    false
}

use tokio_tungstenite::tungstenite;

async fn client(mut socket: WebSocket, slot: ClientSlot, peer: SocketAddr) {
    let shared = slot.0.clone();
    let link = &shared.link;
    link.set_connected(true);
    link.set_detail(format!(
        "{} client {peer} connected over {}",
        shared.device.name(),
        shared.scheme
    ));
    let mut xr = XrInput::new(shared.device, &shared.mapping);
    let mut rate = RateLimit::new(shared.max_rate_hz, Instant::now());
    let mut status_every = tokio::time::interval_at(
        tokio::time::Instant::now() + Duration::from_secs(1),
        Duration::from_secs(1),
    );
    let mut close: Option<(u16, &'static str)> = None;
    loop {
        tokio::select! {
            message = socket.recv() => {
                let message = match message {
                    None => break,
                    Some(Ok(m)) => m,
                    Some(Err(e)) => {
                        if is_oversized(&e) {
                            link.note_refused("oversized");
                            close = Some((1009, "message too big"));
                        } else {
                            tracing::debug!("web client {peer}: {e}");
                        }
                        break;
                    }
                };
                let received_at = Instant::now();
                match message {
                    Message::Text(text) => {
                        if !rate.allow(received_at) {
                            link.note_refused("rate");
                            continue;
                        }
                        match parse_message(text.as_str()) {
                            Ok(ClientMessage::Sample(sample)) => {
                                for input in xr.sample(&sample) {
                                    // rejections are counted by the link
                                    let _ = link.push(input, received_at);
                                }
                            }
                            Ok(ClientMessage::Hello { device, .. }) => {
                                if device != shared.device.name() {
                                    close = Some((1008, "this ds4d takes another device (--input)"));
                                    break;
                                }
                            }
                            Ok(ClientMessage::End) => {
                                for input in xr.end() {
                                    let _ = link.push(input, received_at);
                                }
                            }
                            Err(Malformed) => link.reject_malformed(),
                        }
                    }
                    Message::Binary(_) => {
                        if rate.allow(received_at) {
                            link.note_refused("binary");
                        } else {
                            link.note_refused("rate");
                        }
                    }
                    Message::Close(_) => break,
                    Message::Ping(_) | Message::Pong(_) => {}
                }
            }
            _ = status_every.tick() => {
                let counters = link.counters();
                let status = serde_json::json!({
                    "type": "status",
                    "accepted": counters.poses_accepted,
                    "rejected": counters.rejected_total(),
                    "detail": format!("{} samples accepted", counters.poses_accepted),
                });
                if socket.send(Message::Text(status.to_string().into())).await.is_err() {
                    break;
                }
            }
        }
    }
    if let Some((code, reason)) = close {
        let _ = socket
            .send(Message::Close(Some(CloseFrame {
                code,
                reason: reason.into(),
            })))
            .await;
    }
    let now = Instant::now();
    for input in xr.end() {
        let _ = link.push(input, now);
    }
    link.set_connected(false);
    link.set_detail(format!(
        "{} client {peer} left; waiting for the next",
        shared.device.name()
    ));
    drop(slot);
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn tokens_compare_whole_and_the_rate_limit_allows_its_rate() {
        let token = new_token();
        assert_eq!(token.len(), 32);
        assert_ne!(token, new_token());
        assert!(same_secret(&token, &token.clone()));
        assert!(!same_secret(&token, &token[..31]));
        let last = if token.ends_with('0') { '1' } else { '0' };
        assert!(!same_secret(&token, &format!("{}{last}", &token[..31])));
        let t0 = Instant::now();
        let mut limit = RateLimit::new(100.0, t0);
        // a burst of a quarter second, then 100 a second
        let burst = (0..100).filter(|_| limit.allow(t0)).count();
        assert_eq!(burst, 25);
        let steady = (1..=1000)
            .filter(|k| limit.allow(t0 + Duration::from_micros(1000 * k)))
            .count();
        assert!((99..=101).contains(&steady), "{steady}");
        assert_eq!(host_port("::1", 8443), "[::1]:8443");
        assert_eq!(host_port("127.0.0.1", 8443), "127.0.0.1:8443");
    }
}

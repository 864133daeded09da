//! The live view's front door: clients of the published Foxglove WebSocket protocol
//! (`foxglove.websocket.v1`: `@foxglove/ws-protocol`, Lichtblick) as well as the SDK's own.
//!
//! The `foxglove` 0.30 server negotiates only `foxglove.sdk.v1` and `foxglove.sdk.v1.1` (fixed
//! constants, no option), while its `foxglove.sdk.v1` messages are the published protocol's v1
//! (inline schemas in `advertise`, the same binary frames). So the SDK's server listens on a
//! loopback port of its own and this front, on the address asked for, passes every connection
//! through: in the upgrade request of a client that offers `foxglove.websocket.v1` and none of
//! the SDK's subprotocols it adds `foxglove.sdk.v1`, and in the answer it names the client's
//! `foxglove.websocket.v1` again; every other byte, both ways, unchanged. Two threads per
//! client copy the bytes (a few clients, ≤ 200 messages a second per channel), so the SDK's
//! per-client queue still decides what a slow client loses.

use std::io::{self, Read, Write};
use std::net::{Shutdown, SocketAddr, TcpListener, TcpStream};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Condvar, Mutex};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

/// The published protocol's subprotocol.
pub const PUBLISHED: &str = "foxglove.websocket.v1";
/// The SDK's subprotocols; the first is the published v1 under the SDK's name.
const SDK: [&str; 2] = ["foxglove.sdk.v1", "foxglove.sdk.v1.1"];
/// The longest HTTP head accepted (request or answer).
const MAX_HEAD: usize = 16 * 1024;
const SUBPROTOCOL_HEADER: &str = "sec-websocket-protocol";

/// How long a dropped front waits for the server's last bytes (its close frames) to reach the
/// clients it passes through.
const DRAIN: Duration = Duration::from_secs(1);

/// The listening front; stops (and stops accepting) when dropped.
#[derive(Debug)]
pub struct Front {
    addr: SocketAddr,
    stop: Arc<AtomicBool>,
    thread: Option<JoinHandle<()>>,
    /// Connections whose server-to-client copy is still running.
    passing: Arc<(Mutex<usize>, Condvar)>,
}

impl Front {
    /// Listens on `addr` (port 0: any free port) and passes connections on to `backend`.
    pub fn start(addr: SocketAddr, backend: SocketAddr) -> io::Result<Self> {
        let listener = TcpListener::bind(addr)?;
        let addr = listener.local_addr()?;
        let stop = Arc::new(AtomicBool::new(false));
        let accepting = stop.clone();
        let passing = Arc::new((Mutex::new(0usize), Condvar::new()));
        let counted = passing.clone();
        let thread = std::thread::Builder::new().name("live-front".into()).spawn(move || {
            for client in listener.incoming() {
                if accepting.load(Ordering::Acquire) {
                    break;
                }
                let Ok(client) = client else { continue };
                let connection = Passing::new(&counted);
                // A client that fails its handshake is dropped, as the SDK's server drops it.
                let _ = std::thread::Builder::new().name("live-front-client".into()).spawn(move || {
                    let _connection = connection;
                    drop(pass_through(client, backend))
                });
            }
        })?;
        Ok(Self { addr, stop, thread: Some(thread), passing })
    }

    /// The address the front listens on.
    pub fn addr(&self) -> SocketAddr {
        self.addr
    }
}

impl Drop for Front {
    /// Stops accepting (a connection to itself wakes the accepting thread), then waits (at most
    /// `DRAIN`) for the connections passed through to end: they end when the SDK's server closes
    /// them.
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Release);
        let wake = match self.addr {
            SocketAddr::V4(a) if a.ip().is_unspecified() => SocketAddr::from(([127, 0, 0, 1], a.port())),
            SocketAddr::V6(a) if a.ip().is_unspecified() => {
                SocketAddr::from(([0u16, 0, 0, 0, 0, 0, 0, 1], a.port()))
            }
            addr => addr,
        };
        if TcpStream::connect(wake).is_ok()
            && let Some(thread) = self.thread.take()
        {
            let _ = thread.join();
        }
        // The server stopped first: what it sent last (a close frame) reaches each client before
        // the process may exit, unless a client stalls past `DRAIN`.
        let (count, changed) = &*self.passing;
        let deadline = Instant::now() + DRAIN;
        let mut left = count.lock().unwrap_or_else(|e| e.into_inner());
        while *left > 0 {
            let Some(wait) = deadline.checked_duration_since(Instant::now()) else { break };
            left = changed.wait_timeout(left, wait).unwrap_or_else(|e| e.into_inner()).0;
        }
    }
}

/// One connection passed through, counted while its thread runs.
struct Passing(Arc<(Mutex<usize>, Condvar)>);

impl Passing {
    fn new(passing: &Arc<(Mutex<usize>, Condvar)>) -> Self {
        *passing.0.lock().unwrap_or_else(|e| e.into_inner()) += 1;
        Self(passing.clone())
    }
}

impl Drop for Passing {
    fn drop(&mut self) {
        let (count, changed) = &*self.0;
        *count.lock().unwrap_or_else(|e| e.into_inner()) -= 1;
        changed.notify_all();
    }
}

/// One client: the upgrade request and its answer adapted, then the bytes both ways.
fn pass_through(mut client: TcpStream, backend: SocketAddr) -> io::Result<()> {
    let (request, early) = read_head(&mut client)?;
    let (request, published_only) = offer_sdk(&request);
    let mut server = TcpStream::connect(backend)?;
    server.write_all(request.as_bytes())?;
    server.write_all(&early)?;
    let (answer, after) = read_head(&mut server)?;
    let answer = if published_only { answer_published(&answer) } else { answer };
    client.write_all(answer.as_bytes())?;
    client.write_all(&after)?;
    let (mut client_in, mut server_out) = (client.try_clone()?, server.try_clone()?);
    std::thread::Builder::new().name("live-front-up".into()).spawn(move || {
        let _ = io::copy(&mut client_in, &mut server_out);
        let _ = server_out.shutdown(Shutdown::Write);
    })?;
    let copied = io::copy(&mut server, &mut client);
    let _ = client.shutdown(Shutdown::Write);
    copied.map(drop)
}

/// Reads an HTTP head (up to its blank line); returns it and whatever was read after it.
fn read_head(stream: &mut TcpStream) -> io::Result<(String, Vec<u8>)> {
    let mut bytes = Vec::with_capacity(1024);
    let mut chunk = [0u8; 1024];
    loop {
        let n = stream.read(&mut chunk)?;
        if n == 0 {
            return Err(io::Error::new(
                io::ErrorKind::UnexpectedEof,
                "closed before the end of the HTTP head",
            ));
        }
        bytes.extend_from_slice(&chunk[..n]);
        if let Some(end) = bytes.windows(4).position(|w| w == b"\r\n\r\n") {
            let rest = bytes.split_off(end + 4);
            let head = String::from_utf8(bytes)
                .map_err(|_| io::Error::new(io::ErrorKind::InvalidData, "an HTTP head that is not UTF-8"))?;
            return Ok((head, rest));
        }
        if bytes.len() > MAX_HEAD {
            return Err(io::Error::new(io::ErrorKind::InvalidData, "an HTTP head over 16 KiB"));
        }
    }
}

/// The subprotocols a head's `Sec-WebSocket-Protocol` lines offer.
fn offered(head: &str) -> Vec<&str> {
    head.split("\r\n")
        .filter_map(|line| line.split_once(':'))
        .filter(|(name, _)| name.trim().eq_ignore_ascii_case(SUBPROTOCOL_HEADER))
        .flat_map(|(_, value)| value.split(','))
        .map(str::trim)
        .filter(|token| !token.is_empty())
        .collect()
}

/// The request with `foxglove.sdk.v1` offered too when the client offers the published protocol
/// and none of the SDK's; true if it did.
fn offer_sdk(request: &str) -> (String, bool) {
    let tokens = offered(request);
    if !tokens.contains(&PUBLISHED) || tokens.iter().any(|t| SDK.contains(t)) {
        return (request.to_string(), false);
    }
    let body = request.strip_suffix("\r\n\r\n").unwrap_or(request);
    (format!("{body}\r\n{SUBPROTOCOL_HEADER}: {}\r\n\r\n", SDK[0]), true)
}

/// The SDK's answer with its subprotocol named as the published one the client offered.
fn answer_published(answer: &str) -> String {
    answer
        .split("\r\n")
        .map(|line| match line.split_once(':') {
            Some((name, value))
                if name.trim().eq_ignore_ascii_case(SUBPROTOCOL_HEADER) && value.trim() == SDK[0] =>
            {
                format!("{name}: {PUBLISHED}")
            }
            _ => line.to_string(),
        })
        .collect::<Vec<_>>()
        .join("\r\n")
}

#[cfg(test)]
mod tests {
    use super::*;

    const REQUEST: &str =
        "GET / HTTP/1.1\r\nHost: x\r\nUpgrade: websocket\r\nSec-WebSocket-Protocol: {}\r\n\r\n";

    fn request(protocols: &str) -> String {
        REQUEST.replace("{}", protocols)
    }

    #[test]
    fn only_a_client_of_the_published_protocol_alone_gets_the_sdk_offered_for_it() {
        let (adapted, changed) = offer_sdk(&request("foxglove.websocket.v1"));
        assert!(changed);
        assert_eq!(offered(&adapted), [PUBLISHED, "foxglove.sdk.v1"]);
        assert!(adapted.ends_with("\r\n\r\n"), "{adapted:?}");
        for untouched in ["foxglove.sdk.v1", "foxglove.websocket.v1, foxglove.sdk.v1.1", "other"] {
            assert_eq!(offer_sdk(&request(untouched)), (request(untouched), false), "{untouched}");
        }
    }

    #[test]
    fn the_answer_names_the_published_protocol() {
        let answer = "HTTP/1.1 101 Switching Protocols\r\nsec-websocket-protocol: foxglove.sdk.v1\r\n\r\n";
        let adapted = answer_published(answer);
        assert_eq!(offered(&adapted), [PUBLISHED]);
        assert!(adapted.starts_with("HTTP/1.1 101 ") && adapted.ends_with("\r\n\r\n"), "{adapted:?}");
        let refused = "HTTP/1.1 400 Bad Request\r\ncontent-length: 0\r\n\r\n";
        assert_eq!(answer_published(refused), refused);
    }
}

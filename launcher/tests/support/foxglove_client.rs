//! A minimal Foxglove WebSocket client (subprotocol `foxglove.sdk.v1`), shared by
//! `tests/live.rs` and `examples/live_client.rs`: subscribes to every advertised channel and
//! collects what arrives until the server closes the connection.

use serde_json::{Value, json};
use std::collections::BTreeMap;
use std::net::{SocketAddr, TcpStream};
use std::time::Duration;
use tungstenite::client::IntoClientRequest;
use tungstenite::{Message, WebSocket};

/// What went wrong, in words.
pub type Error = Box<dyn std::error::Error>;

/// One advertised channel and what arrived on it: (log time ns, JSON payload).
#[derive(Debug)]
pub struct Received {
    /// The channel's topic.
    pub topic: String,
    /// Its advertised JSON schema.
    pub schema: Value,
    /// Its messages in arrival order.
    pub messages: Vec<(u64, Value)>,
}

/// Connects to `url` (`ws://HOST:PORT`) as Foxglove does, subscribes to every channel of the
/// first advertisement and reads until the server closes; a read waits at most `timeout`.
/// Returns the channels by subscription id.
pub fn watch(url: &str, timeout: Duration) -> Result<BTreeMap<u32, Received>, Error> {
    let addr: SocketAddr = url.trim_start_matches("ws://").parse()?;
    let stream = TcpStream::connect(addr)?;
    stream.set_read_timeout(Some(timeout))?;
    let mut request = url.into_client_request()?;
    request.headers_mut().insert("Sec-WebSocket-Protocol", "foxglove.sdk.v1".parse()?);
    let (mut socket, response) = tungstenite::client(request, stream).map_err(|e| e.to_string())?;
    let protocol = response.headers().get("sec-websocket-protocol");
    if protocol.is_none_or(|p| p != "foxglove.sdk.v1") {
        return Err(format!("the server answered subprotocol {protocol:?}").into());
    }
    let mut channels = BTreeMap::new();
    loop {
        match socket.read() {
            Ok(Message::Text(text)) => on_text(&mut socket, &text, &mut channels)?,
            Ok(Message::Binary(data)) => on_binary(&data, &mut channels)?,
            Ok(Message::Close(_)) => break,
            Ok(_) => {}
            // The launcher may exit before its server's close frame is out.
            Err(tungstenite::Error::ConnectionClosed | tungstenite::Error::AlreadyClosed) => break,
            Err(tungstenite::Error::Io(e))
                if !matches!(e.kind(), std::io::ErrorKind::WouldBlock | std::io::ErrorKind::TimedOut) =>
            {
                break;
            }
            Err(e) => return Err(format!("reading {url}: {e}").into()),
        }
    }
    Ok(channels)
}

/// The advertisement: subscribe to each channel under its advertised id.
fn on_text(
    socket: &mut WebSocket<TcpStream>,
    text: &str,
    channels: &mut BTreeMap<u32, Received>,
) -> Result<(), Error> {
    let message: Value = serde_json::from_str(text)?;
    if message["op"] != "advertise" {
        return Ok(());
    }
    let mut subscriptions = Vec::new();
    for channel in message["channels"].as_array().ok_or("an advertisement without channels")? {
        if channel["encoding"] != "json" || channel["schemaEncoding"] != "jsonschema" {
            return Err(format!("not a JSON channel with a JSON schema: {channel}").into());
        }
        let id = channel["id"].as_u64().ok_or("a channel without an id")?;
        let subscription = u32::try_from(id)?;
        let schema = serde_json::from_str(channel["schema"].as_str().ok_or("a channel without a schema")?)?;
        let topic = channel["topic"].as_str().ok_or("a channel without a topic")?.to_string();
        channels.insert(subscription, Received { topic, schema, messages: Vec::new() });
        subscriptions.push(json!({ "id": subscription, "channelId": id }));
    }
    let subscribe = json!({ "op": "subscribe", "subscriptions": subscriptions });
    socket.send(Message::text(subscribe.to_string()))?;
    Ok(())
}

/// A message-data frame: opcode 1, subscription id (u32 LE), log time (u64 LE), payload.
fn on_binary(data: &[u8], channels: &mut BTreeMap<u32, Received>) -> Result<(), Error> {
    if data.len() < 13 || data[0] != 1 {
        return Err(
            format!("not a message-data frame: {} bytes, opcode {:?}", data.len(), data.first()).into()
        );
    }
    let id = u32::from_le_bytes(data[1..5].try_into()?);
    let log_time = u64::from_le_bytes(data[5..13].try_into()?);
    let payload = serde_json::from_slice(&data[13..])
        .map_err(|e| format!("{e}: {}", String::from_utf8_lossy(&data[13..])))?;
    let channel = channels.get_mut(&id).ok_or_else(|| format!("data for subscription {id}, never made"))?;
    channel.messages.push((log_time, payload));
    Ok(())
}

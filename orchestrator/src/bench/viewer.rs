//! A Foxglove viewer for the benchmark: a WebSocket client on a thread of its own that
//! subscribes to every channel the live view advertises and reads every message (as the app
//! does, without drawing), so `formation bench` measures a run with a viewer attached.

use anyhow::{bail, Context, Result};
use std::net::TcpStream;
use std::thread::JoinHandle;
use tungstenite::client::IntoClientRequest;
use tungstenite::stream::MaybeTlsStream;
use tungstenite::{Message, WebSocket};

/// The subprotocol the live view speaks.
const SUBPROTOCOL: &str = "foxglove.sdk.v1";

/// A viewer reading a live view until it closes.
pub struct Attached {
    reader: JoinHandle<Result<Seen>>,
}

/// What the viewer read.
#[derive(Debug, Clone, Copy, Default)]
pub struct Seen {
    pub messages: u64,
    pub bytes: u64,
}

type Socket = WebSocket<MaybeTlsStream<TcpStream>>;

/// Subscribes to each channel of an `advertise` message.
fn subscribe(ws: &mut Socket, advertise: &serde_json::Value, next_id: &mut u64) -> Result<()> {
    let Some(channels) = advertise["channels"].as_array() else {
        return Ok(());
    };
    let subscriptions: Vec<_> = channels
        .iter()
        .filter_map(|c| c["id"].as_u64())
        .map(|channel| {
            *next_id += 1;
            serde_json::json!({"id": *next_id, "channelId": channel})
        })
        .collect();
    let text = serde_json::json!({"op": "subscribe", "subscriptions": subscriptions}).to_string();
    ws.send(Message::text(text))
        .context("the benchmark's viewer: subscribing")
}

/// Reads until the view closes.
fn read(mut ws: Socket, mut next_id: u64) -> Result<Seen> {
    let mut seen = Seen::default();
    loop {
        match ws.read() {
            Ok(Message::Text(t)) => {
                let j: serde_json::Value = serde_json::from_str(t.as_str()).unwrap_or_default();
                if j["op"] == "advertise" {
                    subscribe(&mut ws, &j, &mut next_id)?;
                }
            }
            Ok(Message::Binary(b)) => {
                seen.messages += 1;
                seen.bytes += b.len() as u64;
            }
            Ok(_) => {}
            Err(tungstenite::Error::ConnectionClosed | tungstenite::Error::AlreadyClosed) => {
                return Ok(seen)
            }
            Err(tungstenite::Error::Protocol(_) | tungstenite::Error::Io(_)) => return Ok(seen),
            Err(e) => return Err(e).context("the benchmark's viewer"),
        }
    }
}

impl Attached {
    /// Connects to the view at `url` and subscribes to what it advertises at once; reads on.
    pub fn connect(url: &str) -> Result<Self> {
        let mut request = url
            .into_client_request()
            .with_context(|| format!("the benchmark's viewer: {url}"))?;
        request.headers_mut().insert(
            "Sec-WebSocket-Protocol",
            tungstenite::http::HeaderValue::from_static(SUBPROTOCOL),
        );
        let (mut ws, _) = tungstenite::connect(request)
            .with_context(|| format!("the benchmark's viewer: connecting to {url}"))?;
        // serverInfo, then the channels there are: subscribed before the run starts
        let mut next_id = 0;
        let mut advertised = false;
        while !advertised {
            match ws.read().context("the benchmark's viewer: reading")? {
                Message::Text(t) => {
                    let j: serde_json::Value = serde_json::from_str(t.as_str())
                        .context("the benchmark's viewer: a message that is not JSON")?;
                    if j["op"] == "advertise" {
                        subscribe(&mut ws, &j, &mut next_id)?;
                        advertised = true;
                    }
                }
                Message::Close(_) => bail!("the view closed before it advertised"),
                _ => {}
            }
        }
        let reader = std::thread::Builder::new()
            .name("bench-viewer".into())
            .spawn(move || read(ws, next_id))
            .context("starting the benchmark's viewer")?;
        Ok(Self { reader })
    }

    /// What it read, once the view has closed.
    pub fn finish(self) -> Result<Seen> {
        match self.reader.join() {
            Ok(r) => r,
            Err(_) => bail!("the benchmark's viewer failed"),
        }
    }
}

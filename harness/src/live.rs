//! Watching a run as it happens: a Foxglove WebSocket server (Foxglove's own SDK, the
//! `foxglove` crate, protocol `foxglove.websocket.v1`) with every channel the recording has,
//! the 3-D scene ([`crate::scene`]) among them, each message published as it is recorded.
//!
//! The recorder's writer thread hands each message to [`LiveView::publish`] as it writes it,
//! so watching changes nothing in the run: the loop never waits for a viewer. A channel
//! nobody subscribes to costs nothing.

use std::collections::BTreeSet;
use std::net::SocketAddr;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use cmor_recorder::topics::Topic;
use foxglove::websocket::{ChannelView, Client, ServerListener};
use foxglove::{ChannelBuilder, Context, PartialMetadata, RawChannel, Schema, WebSocketServer};

/// One message when the harness is done serving, after every other: a viewer that has it has
/// had everything (each viewer's messages are sent in order), and may close.
pub const END_TOPIC: &str = "/live/end";
/// How long the server stays up for viewers still connected once the harness is done: their
/// queues are sent meanwhile (stopping the server drops what is still queued).
const LINGER: Duration = Duration::from_secs(3);
const END_SCHEMA: &str = r#"{"title":"cmor.LiveEnd","type":"object","properties":{"reason":{"type":"string"}}}"#;

/// Messages queued per viewer before the oldest are dropped (the SDK's default is 1024: a
/// 1 kHz run has twenty CAN frames a millisecond).
const BACKLOG_MESSAGES: usize = 1 << 16;
/// With `wait_for_viewer`: the run starts once a viewer's subscriptions have been quiet this
/// long (a client subscribes to its channels one message at a time).
const SUBSCRIPTIONS_SETTLED: Duration = Duration::from_millis(300);

/// How to serve a run.
#[derive(Debug, Clone)]
pub struct LiveOptions {
    /// Where to listen; port 0 picks a free one ([`LiveView::address`] says which).
    pub address: SocketAddr,
    /// The server's name, as Foxglove shows it.
    pub name: String,
}

/// A live view that could not be started.
#[derive(Debug, thiserror::Error)]
pub enum LiveError {
    /// The server could not listen.
    #[error("live view on {address}: {source}")]
    Listen {
        /// Where it tried.
        address: SocketAddr,
        /// Why not.
        source: foxglove::FoxgloveError,
    },
    /// A channel could not be made.
    #[error("live view channel {topic}: {source}")]
    Channel {
        /// Its topic.
        topic: &'static str,
        /// Why not.
        source: foxglove::FoxgloveError,
    },
}

/// Viewers' subscriptions, for [`LiveView::wait_for_viewer`].
#[derive(Debug, Default)]
struct Subscriptions {
    /// (client, channel) pairs subscribed now.
    active: Mutex<BTreeSet<(u32, u64)>>,
    last_change: Mutex<Option<Instant>>,
}

impl ServerListener for Subscriptions {
    fn on_subscribe(&self, client: Client, channel: ChannelView) {
        if let Ok(mut active) = self.active.lock() {
            active.insert((client.id().into(), u64::from(channel.id())));
        }
        if let Ok(mut last) = self.last_change.lock() {
            *last = Some(Instant::now());
        }
    }

    fn on_unsubscribe(&self, client: Client, channel: ChannelView) {
        if let Ok(mut active) = self.active.lock() {
            active.remove(&(client.id().into(), u64::from(channel.id())));
        }
    }
}

/// A run being served.
pub struct LiveView {
    /// Keeps the channels and the server bound to each other.
    _context: Arc<Context>,
    server: Option<foxglove::WebSocketServerHandle>,
    address: SocketAddr,
    /// The recording's channels, by [`Topic::index`].
    channels: Vec<Arc<RawChannel>>,
    end: Arc<RawChannel>,
    subscriptions: Arc<Subscriptions>,
}

impl std::fmt::Debug for LiveView {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("LiveView").field("address", &self.address).finish_non_exhaustive()
    }
}

fn nanos(at: Duration) -> u64 {
    u64::try_from(at.as_nanos()).unwrap_or(u64::MAX)
}

impl LiveView {
    /// Start serving: the server listens, the channels are advertised.
    pub fn start(options: &LiveOptions) -> Result<Self, LiveError> {
        let context = Context::new();
        let mut channels = Vec::new();
        for topic in Topic::ALL {
            let schema = Schema::new(topic.schema_name(), "protobuf", topic.schema().to_vec());
            let channel = ChannelBuilder::new(topic.name())
                .context(&context)
                .message_encoding("protobuf")
                .schema(schema)
                .build_raw()
                .map_err(|source| LiveError::Channel { topic: topic.name(), source })?;
            channels.push(channel);
        }
        let end = ChannelBuilder::new(END_TOPIC)
            .context(&context)
            .message_encoding("json")
            .schema(Schema::new("cmor.LiveEnd", "jsonschema", END_SCHEMA.as_bytes().to_vec()))
            .build_raw()
            .map_err(|source| LiveError::Channel { topic: END_TOPIC, source })?;
        let subscriptions = Arc::new(Subscriptions::default());
        let server = WebSocketServer::new()
            .name(options.name.clone())
            .bind(options.address.ip().to_string(), options.address.port())
            .message_backlog_size(BACKLOG_MESSAGES)
            .listener(subscriptions.clone())
            .context(&context)
            .start_blocking()
            .map_err(|source| LiveError::Listen { address: options.address, source })?;
        let address = SocketAddr::new(options.address.ip(), server.port());
        Ok(Self { _context: context, server: Some(server), address, channels, end, subscriptions })
    }

    /// Where it listens.
    pub fn address(&self) -> SocketAddr {
        self.address
    }

    /// Block until a viewer has subscribed to at least one channel and its subscriptions have
    /// settled, or `stop` is set.
    pub fn wait_for_viewer(&self, stop: &AtomicBool) {
        while !stop.load(Ordering::Relaxed) {
            let subscribed = self.subscriptions.active.lock().is_ok_and(|active| !active.is_empty());
            let settled = self
                .subscriptions
                .last_change
                .lock()
                .ok()
                .and_then(|last| *last)
                .is_some_and(|last| last.elapsed() >= SUBSCRIPTIONS_SETTLED);
            if subscribed && settled {
                return;
            }
            std::thread::sleep(Duration::from_millis(20));
        }
    }

    /// One recorded message, as it is written: on its channel, at its run time.
    pub fn publish(&self, topic: Topic, at: Duration, encoded: &[u8]) {
        if let Some(channel) = self.channels.get(topic.index()) {
            channel.log_with_meta(encoded, PartialMetadata::with_log_time(nanos(at)));
        }
    }
}

impl Drop for LiveView {
    /// Stop serving: the end message goes out after everything else, viewers still connected
    /// get up to `LINGER` (3 s) to take what is queued for them (a viewer that closes on the end
    /// message ends the wait), then the server stops.
    fn drop(&mut self) {
        let Some(server) = self.server.take() else { return };
        self.end.log(br#"{"reason":"the harness is done"}"#);
        let started = Instant::now();
        while server.client_count() > 0 && started.elapsed() < LINGER {
            std::thread::sleep(Duration::from_millis(20));
        }
        server.stop().wait_blocking();
    }
}

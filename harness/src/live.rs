//! Watching a run as it happens: a Foxglove WebSocket server (Foxglove's own SDK, the
//! `foxglove` crate, protocol `foxglove.websocket.v1`) with every channel the recording has,
//! each message published as it is recorded, plus a 3-D scene of the robot on its tilted
//! plane: `/tf` (`foxglove.FrameTransforms`: world → plane → robot, from the true pose) and
//! `/scene` (`foxglove.SceneUpdate`: the plane, the body and its four wheels).
//!
//! The recorder's writer thread hands each message to [`LiveView::publish`] as it writes it,
//! so watching changes nothing in the run: the loop never waits for a viewer. A channel
//! nobody subscribes to costs nothing.

use std::collections::BTreeSet;
use std::net::SocketAddr;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use cmor_recorder::messages::{PLANE_FRAME, PoseInFrame, planar};
use cmor_recorder::topics::Topic;
use foxglove::messages::{
    Color, CubePrimitive, CylinderPrimitive, FrameTransform, FrameTransforms, Pose, Quaternion, SceneEntity,
    SceneUpdate, Timestamp, Vector3,
};
use foxglove::websocket::{ChannelView, Client, ServerListener};
use foxglove::{Channel, ChannelBuilder, Context, PartialMetadata, RawChannel, Schema, WebSocketServer};
use prost::Message as _;

/// The 3-D scene's topics.
pub const SCENE_TOPIC: &str = "/scene";
/// (See [`SCENE_TOPIC`].)
pub const TRANSFORMS_TOPIC: &str = "/tf";
/// One message when the harness is done serving, after every other: a viewer that has it has
/// had everything (each viewer's messages are sent in order), and may close.
pub const END_TOPIC: &str = "/live/end";
/// How long the server stays up for viewers still connected once the harness is done: their
/// queues are sent meanwhile (stopping the server drops what is still queued).
const LINGER: Duration = Duration::from_secs(3);
const END_SCHEMA: &str = r#"{"title":"cmor.LiveEnd","type":"object","properties":{"reason":{"type":"string"}}}"#;

/// The frame the plane is tilted in: z up, against gravity.
pub const WORLD_FRAME: &str = "world";
/// The robot's body frame: x forward, z out of the plane.
pub const ROBOT_FRAME: &str = "robot";

/// The body as drawn: a box on four wheels (m). The paper's CMo-R is about this size.
const BODY_SIZE_M: [f64; 3] = [0.45, 0.36, 0.12];
const WHEEL_RADIUS_M: f64 = 0.06;
const WHEEL_WIDTH_M: f64 = 0.05;
/// Half the plane's side as drawn (m).
const PLANE_HALF_SIDE_M: f64 = 3.0;
/// The robot's transform at most this often (run time): a 3-D panel needs no more.
const TRANSFORM_PERIOD: Duration = Duration::from_millis(20);
/// The scene again this often (run time), for viewers that join late.
const SCENE_PERIOD: Duration = Duration::from_secs(1);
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

/// Where the 3-D scene stands.
#[derive(Debug, Default)]
struct SceneClock {
    last_transform: Option<Duration>,
    last_scene: Option<Duration>,
}

/// A run being served.
pub struct LiveView {
    /// Keeps the channels and the server bound to each other.
    _context: Arc<Context>,
    server: Option<foxglove::WebSocketServerHandle>,
    address: SocketAddr,
    /// The recording's channels, by [`Topic::index`].
    channels: Vec<Arc<RawChannel>>,
    transforms: Channel<FrameTransforms>,
    scene: Channel<SceneUpdate>,
    end: Arc<RawChannel>,
    subscriptions: Arc<Subscriptions>,
    /// The plane's tilt (rad, as f64 bits): the run being served sets it.
    tilt_rad_bits: AtomicU64,
    clock: Mutex<SceneClock>,
}

impl std::fmt::Debug for LiveView {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("LiveView").field("address", &self.address).finish_non_exhaustive()
    }
}

fn nanos(at: Duration) -> u64 {
    u64::try_from(at.as_nanos()).unwrap_or(u64::MAX)
}

fn timestamp(at: Duration) -> Timestamp {
    Timestamp::new(u32::try_from(at.as_secs()).unwrap_or(u32::MAX), at.subsec_nanos())
}

/// A rotation of `angle_rad` about the unit axis `(x, y, z)`.
fn rotation(axis: [f64; 3], angle_rad: f64) -> Quaternion {
    let (sin_half, cos_half) = (0.5 * angle_rad).sin_cos();
    Quaternion { x: axis[0] * sin_half, y: axis[1] * sin_half, z: axis[2] * sin_half, w: cos_half }
}

fn pose(x: f64, y: f64, z: f64, orientation: Quaternion) -> Option<Pose> {
    Some(Pose { position: Some(Vector3 { x, y, z }), orientation: Some(orientation) })
}

fn color(r: f64, g: f64, b: f64, a: f64) -> Option<Color> {
    Some(Color { r, g, b, a })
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
        let transforms = ChannelBuilder::new(TRANSFORMS_TOPIC).context(&context).build::<FrameTransforms>();
        let scene = ChannelBuilder::new(SCENE_TOPIC).context(&context).build::<SceneUpdate>();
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
        Ok(Self {
            _context: context,
            server: Some(server),
            address,
            channels,
            transforms,
            scene,
            end,
            subscriptions,
            tilt_rad_bits: AtomicU64::new(0.0f64.to_bits()),
            clock: Mutex::new(SceneClock::default()),
        })
    }

    /// The next run's plane: its tilt from the horizontal (0 for a kinematic plant). The scene
    /// is sent again at once.
    pub fn set_tilt(&self, tilt_rad: f64) {
        self.tilt_rad_bits.store(tilt_rad.to_bits(), Ordering::Relaxed);
        if let Ok(mut clock) = self.clock.lock() {
            *clock = SceneClock::default();
        }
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

    /// One recorded message, as it is written: on its channel, at its run time; the true pose
    /// also moves the robot in the 3-D scene.
    pub fn publish(&self, topic: Topic, at: Duration, encoded: &[u8]) {
        if let Some(channel) = self.channels.get(topic.index()) {
            channel.log_with_meta(encoded, PartialMetadata::with_log_time(nanos(at)));
        }
        if topic == Topic::TruePose
            && (self.transforms.has_sinks() || self.scene.has_sinks())
            && let Ok(truth) = PoseInFrame::decode(encoded)
        {
            self.robot_moved(at, &truth);
        }
    }

    fn robot_moved(&self, at: Duration, truth: &PoseInFrame) {
        let Ok(mut clock) = self.clock.lock() else { return };
        let due = |last: Option<Duration>, period: Duration| last.is_none_or(|last| at >= last + period || at < last);
        if due(clock.last_transform, TRANSFORM_PERIOD) {
            clock.last_transform = Some(at);
            let (x_m, y_m, heading_rad) = planar(truth);
            let transforms = FrameTransforms {
                transforms: vec![
                    FrameTransform {
                        timestamp: Some(timestamp(at)),
                        parent_frame_id: WORLD_FRAME.into(),
                        child_frame_id: PLANE_FRAME.into(),
                        translation: Some(Vector3 { x: 0.0, y: 0.0, z: 0.0 }),
                        // The plane's y axis climbs: a wall (90°) stands on the world's x axis.
                        rotation: Some(rotation(
                            [1.0, 0.0, 0.0],
                            f64::from_bits(self.tilt_rad_bits.load(Ordering::Relaxed)),
                        )),
                    },
                    FrameTransform {
                        timestamp: Some(timestamp(at)),
                        parent_frame_id: PLANE_FRAME.into(),
                        child_frame_id: ROBOT_FRAME.into(),
                        translation: Some(Vector3 { x: x_m, y: y_m, z: 0.0 }),
                        rotation: Some(rotation([0.0, 0.0, 1.0], heading_rad)),
                    },
                ],
            };
            self.transforms.log_with_meta(&transforms, PartialMetadata::with_log_time(nanos(at)));
        }
        if due(clock.last_scene, SCENE_PERIOD) {
            clock.last_scene = Some(at);
            self.scene.log_with_meta(&Self::scene_at(at), PartialMetadata::with_log_time(nanos(at)));
        }
    }

    /// The plane and the robot: the body and its wheels, in their frames.
    fn scene_at(at: Duration) -> SceneUpdate {
        let upright = rotation([0.0, 0.0, 1.0], 0.0);
        let plane = SceneEntity {
            timestamp: Some(timestamp(at)),
            frame_id: PLANE_FRAME.into(),
            id: "plane".into(),
            cubes: vec![CubePrimitive {
                pose: pose(0.0, 0.0, -0.005, upright),
                size: Some(Vector3 { x: 2.0 * PLANE_HALF_SIDE_M, y: 2.0 * PLANE_HALF_SIDE_M, z: 0.01 }),
                color: color(0.55, 0.57, 0.6, 0.6),
            }],
            ..SceneEntity::default()
        };
        let [length, width, height] = BODY_SIZE_M;
        // A cylinder's axis is its z: turned onto the body's y for a wheel.
        let axle = rotation([1.0, 0.0, 0.0], std::f64::consts::FRAC_PI_2);
        let wheels = [(1.0, 1.0), (1.0, -1.0), (-1.0, -1.0), (-1.0, 1.0)]
            .map(|(ahead, left)| CylinderPrimitive {
                pose: pose(ahead * 0.35 * length, left * 0.5 * (width + WHEEL_WIDTH_M), WHEEL_RADIUS_M, axle),
                size: Some(Vector3 { x: 2.0 * WHEEL_RADIUS_M, y: 2.0 * WHEEL_RADIUS_M, z: WHEEL_WIDTH_M }),
                bottom_scale: 1.0,
                top_scale: 1.0,
                color: color(0.1, 0.1, 0.1, 1.0),
            })
            .to_vec();
        let robot = SceneEntity {
            timestamp: Some(timestamp(at)),
            frame_id: ROBOT_FRAME.into(),
            id: "robot".into(),
            frame_locked: true,
            cubes: vec![CubePrimitive {
                pose: pose(0.0, 0.0, WHEEL_RADIUS_M + 0.5 * height, upright),
                size: Some(Vector3 { x: length, y: width, z: height }),
                color: color(0.95, 0.55, 0.1, 1.0),
            }],
            cylinders: wheels,
            ..SceneEntity::default()
        };
        SceneUpdate { deletions: Vec::new(), entities: vec![plane, robot] }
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

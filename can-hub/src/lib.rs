//! A socketcand endpoint (`cmor_bus::socketcand`) on any CAN transport — a SocketCAN
//! interface (the `can-hub` program) or a port of an in-process bus (`harness run --realtime
//! --socketcand`) — so that python-can's `socketcand` interface, SavvyCAN, Kayak and other tools
//! join a bench's bus over TCP, from a machine without SocketCAN (macOS, WSL, a CI runner).
//!
//! Every frame of the bus goes to every client in raw mode; a frame a client sends goes on the
//! bus and to the other clients (the hub's own port does not hear what it sends). tokio serves
//! the clients on a thread of the hub's own; the transport is read on another, blocking.

#![warn(missing_docs)]

use std::net::SocketAddr;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

use cmor_bus::socketcand::{self, Command, MessageSplitter};
use cmor_bus::{FrameTransport, Received};
use cmor_protocol::Frame;
use tokio::io::{AsyncReadExt, AsyncWriteExt};
use tokio::net::{TcpListener, TcpStream};
use tokio::sync::broadcast;

/// Why the hub could not start.
#[derive(Debug, thiserror::Error)]
pub enum HubError {
    /// The address could not be listened on.
    #[error("listening on {address}: {source}")]
    Listen {
        /// Where.
        address: SocketAddr,
        /// Why.
        source: std::io::Error,
    },
    /// The hub's threads or runtime could not be made.
    #[error("starting the socketcand endpoint: {0}")]
    Start(std::io::Error),
}

/// A frame on its way to the clients: who sent it (a client's number, or none for the bus) and
/// when the hub saw it.
#[derive(Debug, Clone, Copy)]
struct Passing {
    from_client: Option<u64>,
    at: Duration,
    frame: Frame,
}

/// Frames a slow client may fall behind by before it misses some (it is told, and goes on).
const CLIENT_BACKLOG: usize = 4096;
/// After the last `< ok >` of the handshake, before frames flow: python-can reads that answer
/// with one `recv` and compares it whole, so a frame must not arrive in the same read.
const HANDSHAKE_SETTLE: Duration = Duration::from_millis(50);

/// A running hub; dropping it stops it (its clients are disconnected).
#[derive(Debug)]
pub struct Hub {
    address: SocketAddr,
    stop: Arc<AtomicBool>,
    shutdown: Option<tokio::sync::oneshot::Sender<()>>,
    server: Option<std::thread::JoinHandle<()>>,
}

impl Hub {
    /// Serve `transport`'s bus, named `bus_name` for clients' `< open … >`, on `listen`.
    pub fn start(transport: Arc<dyn FrameTransport>, bus_name: &str, listen: SocketAddr) -> Result<Self, HubError> {
        let runtime =
            tokio::runtime::Builder::new_current_thread().enable_io().enable_time().build().map_err(HubError::Start)?;
        let std_listener =
            std::net::TcpListener::bind(listen).map_err(|source| HubError::Listen { address: listen, source })?;
        let address = std_listener.local_addr().map_err(HubError::Start)?;
        std_listener.set_nonblocking(true).map_err(HubError::Start)?;
        let (frames, _) = broadcast::channel::<Passing>(CLIENT_BACKLOG);
        let stop = Arc::new(AtomicBool::new(false));
        let start = std::time::Instant::now();
        let (from_bus, reader, reader_stop) = (frames.clone(), Arc::clone(&transport), Arc::clone(&stop));
        // The transport's reads block: a thread of their own.
        std::thread::Builder::new()
            .name("socketcand-bus".into())
            .spawn(move || {
                while !reader_stop.load(Ordering::Relaxed) {
                    match reader.receive(Duration::from_millis(100)) {
                        Ok(Some(Received::Data(frame))) => {
                            let _ = from_bus.send(Passing { from_client: None, at: start.elapsed(), frame });
                        }
                        Ok(_) => {}
                        Err(error) => {
                            tracing::error!(%error, "the bus failed; no more frames from it");
                            return;
                        }
                    }
                }
            })
            .map_err(HubError::Start)?;
        let (shutdown, stopped) = tokio::sync::oneshot::channel::<()>();
        let bus_name = bus_name.to_string();
        let server = std::thread::Builder::new()
            .name("socketcand".into())
            .spawn(move || {
                runtime.block_on(async move {
                    let listener = match TcpListener::from_std(std_listener) {
                        Ok(listener) => listener,
                        Err(error) => return tracing::error!(%error, "socketcand endpoint"),
                    };
                    tokio::select! {
                        () = accept_clients(listener, frames, transport, bus_name, start) => {}
                        _ = stopped => {}
                    }
                });
            })
            .map_err(HubError::Start)?;
        tracing::info!(%address, "socketcand endpoint up");
        Ok(Self { address, stop, shutdown: Some(shutdown), server: Some(server) })
    }

    /// Where it listens (the port chosen, when asked for port 0).
    pub fn address(&self) -> SocketAddr {
        self.address
    }
}

impl Drop for Hub {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        if let Some(shutdown) = self.shutdown.take() {
            let _ = shutdown.send(());
        }
        if let Some(server) = self.server.take() {
            let _ = server.join();
        }
    }
}

async fn accept_clients(
    listener: TcpListener,
    frames: broadcast::Sender<Passing>,
    transport: Arc<dyn FrameTransport>,
    bus_name: String,
    start: std::time::Instant,
) {
    let mut clients = 0u64;
    loop {
        let (stream, peer) = match listener.accept().await {
            Ok(accepted) => accepted,
            Err(error) => {
                tracing::warn!(%error, "accepting a socketcand client");
                continue;
            }
        };
        clients += 1;
        let (client, frames, transport, bus) = (clients, frames.clone(), Arc::clone(&transport), bus_name.clone());
        tokio::spawn(async move {
            match client_session(stream, client, frames, transport, &bus, start).await {
                Ok(()) => tracing::info!(%peer, "socketcand client left"),
                Err(error) => tracing::warn!(%peer, %error, "socketcand client session ended"),
            }
        });
    }
}

/// One client: greeting, `open` (of this hub's bus only) and `rawmode`, then frames both ways.
async fn client_session(
    mut stream: TcpStream,
    client: u64,
    frames: broadcast::Sender<Passing>,
    transport: Arc<dyn FrameTransport>,
    bus: &str,
    start: std::time::Instant,
) -> std::io::Result<()> {
    stream.set_nodelay(true)?;
    stream.write_all(socketcand::GREETING.as_bytes()).await?;
    let mut splitter = MessageSplitter::default();
    let mut buffer = [0u8; 1024];
    let mut opened = false;
    let mut receiving: Option<broadcast::Receiver<Passing>> = None;
    loop {
        let incoming = async {
            match receiving.as_mut() {
                Some(frames) => Some(frames.recv().await),
                None => std::future::pending().await,
            }
        };
        tokio::select! {
            read = stream.read(&mut buffer) => {
                let n = read?;
                if n == 0 {
                    return Ok(());
                }
                for message in splitter.push(&buffer[..n]) {
                    let reply = match message.and_then(|m| Command::parse(&m)) {
                        Ok(Command::Open(name)) if name == bus => {
                            opened = true;
                            Some(socketcand::OK.to_string())
                        }
                        Ok(Command::Open(name)) => Some(socketcand::error_message(&format!("no bus {name} here, only {bus}"))),
                        Ok(Command::RawMode) if opened => {
                            stream.write_all(socketcand::OK.as_bytes()).await?;
                            tokio::time::sleep(HANDSHAKE_SETTLE).await;
                            receiving = Some(frames.subscribe());
                            None
                        }
                        Ok(Command::RawMode | Command::Send(_)) if !opened => Some(socketcand::error_message("open a bus first")),
                        Ok(Command::Send(frame)) => match transport.send(&frame) {
                            Ok(()) => {
                                let _ = frames.send(Passing { from_client: Some(client), at: start.elapsed(), frame });
                                None
                            }
                            Err(error) => Some(socketcand::error_message(&error.to_string())),
                        },
                        Ok(Command::RawMode) => None,
                        Ok(Command::Unsupported(name)) => Some(socketcand::error_message(&format!("{name} is not offered: raw mode only"))),
                        Err(error) => Some(socketcand::error_message(&error.to_string())),
                    };
                    if let Some(reply) = reply {
                        stream.write_all(reply.as_bytes()).await?;
                    }
                }
            }
            Some(passing) = incoming => match passing {
                Ok(passing) if passing.from_client != Some(client) => {
                    stream.write_all(socketcand::frame_message(&passing.frame, passing.at).as_bytes()).await?;
                }
                Ok(_) => {}
                Err(broadcast::error::RecvError::Lagged(missed)) => {
                    tracing::warn!(client, missed, "client too slow: frames dropped for it");
                    stream.write_all(socketcand::error_message(&format!("{missed} frames dropped: reading too slowly")).as_bytes()).await?;
                }
                Err(broadcast::error::RecvError::Closed) => return Ok(()),
            },
        }
    }
}

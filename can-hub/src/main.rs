//! `can-hub`: a socketcand endpoint (`cmor_bus::socketcand`) on a SocketCAN interface, so that
//! python-can's `socketcand` interface, SavvyCAN, Kayak and other tools join a bench's bus over
//! TCP — from a machine without SocketCAN (macOS, WSL, a CI runner) or without access to it.
//!
//! Every frame of the bus goes to every client in raw mode; a frame a client sends goes on the
//! bus and to the other clients (the hub's own CAN socket does not hear what it sends). It
//! listens on 127.0.0.1 unless told otherwise: a CAN bus is not something to offer a network.
//! tokio serves the clients; the CAN socket is read on a blocking thread of its own.

use std::net::SocketAddr;
use std::sync::Arc;
use std::time::Duration;

use anyhow::Context;
use clap::Parser;
use cmor_bus::socketcand::{self, Command, MessageSplitter};
use cmor_bus::{Received, SocketCanPort};
use cmor_protocol::Frame;
use tokio::io::{AsyncReadExt, AsyncWriteExt};
use tokio::net::{TcpListener, TcpStream};
use tokio::sync::broadcast;

#[derive(Debug, Parser)]
#[command(name = "can-hub", version, about = "socketcand endpoint: CAN tools join a SocketCAN bus over TCP")]
struct Cli {
    /// The SocketCAN interface to share.
    #[arg(long, default_value = "vcan0")]
    bus: String,
    /// Where to listen (socketcand's port is 29536).
    #[arg(long, default_value = "127.0.0.1:29536")]
    listen: SocketAddr,
    /// Stop after this long (default: until SIGINT/SIGTERM).
    #[arg(long)]
    duration_s: Option<f64>,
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

fn main() -> anyhow::Result<()> {
    cmor_realtime::init_logging();
    let cli = Cli::parse();
    if !cli.duration_s.is_none_or(|s| s.is_finite() && s > 0.0) {
        anyhow::bail!("--duration-s must be a positive number of seconds");
    }
    let port = Arc::new(SocketCanPort::open(&cli.bus)?);
    let runtime = tokio::runtime::Builder::new_current_thread().enable_io().enable_time().build()?;
    runtime.block_on(serve(cli, port))
}

async fn serve(cli: Cli, port: Arc<SocketCanPort>) -> anyhow::Result<()> {
    let listener = TcpListener::bind(cli.listen).await.with_context(|| format!("listening on {}", cli.listen))?;
    tracing::info!(listen = %cli.listen, bus = cli.bus, "socketcand endpoint up");
    let (frames, _) = broadcast::channel::<Passing>(CLIENT_BACKLOG);
    let start = tokio::time::Instant::now();
    let from_bus = frames.clone();
    let reader = Arc::clone(&port);
    // The CAN socket's reads block: a thread of their own.
    std::thread::spawn(move || {
        loop {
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
    });
    let until = async {
        match cli.duration_s {
            Some(seconds) => tokio::time::sleep(Duration::from_secs_f64(seconds)).await,
            None => std::future::pending().await,
        }
    };
    tokio::pin!(until);
    let mut clients = 0u64;
    loop {
        tokio::select! {
            accepted = listener.accept() => {
                let (stream, peer) = accepted.context("accepting a client")?;
                clients += 1;
                let (client, frames, port, bus) = (clients, frames.clone(), Arc::clone(&port), cli.bus.clone());
                tokio::spawn(async move {
                    match client_session(stream, client, frames, port, &bus, start).await {
                        Ok(()) => tracing::info!(%peer, "client left"),
                        Err(error) => tracing::warn!(%peer, %error, "client session ended"),
                    }
                });
            }
            () = &mut until => return Ok(()),
        }
    }
}

/// One client: greeting, `open` (of this hub's bus only) and `rawmode`, then frames both ways.
async fn client_session(
    mut stream: TcpStream,
    client: u64,
    frames: broadcast::Sender<Passing>,
    port: Arc<SocketCanPort>,
    bus: &str,
    start: tokio::time::Instant,
) -> anyhow::Result<()> {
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
                        Ok(Command::Send(frame)) => match port.send(&frame) {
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

//! `can-hub`: a socketcand endpoint on a SocketCAN interface (see the library), so that CAN tools
//! join a bench's bus over TCP. It listens on 127.0.0.1 unless told otherwise: a CAN bus is not
//! something to offer a network.

use std::net::SocketAddr;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

use clap::Parser;
use cmor_bus::SocketCanPort;
use cmor_can_hub::Hub;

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

static SIGNALLED: AtomicBool = AtomicBool::new(false);

fn main() -> anyhow::Result<()> {
    cmor_realtime::init_logging();
    let cli = Cli::parse();
    if !cli.duration_s.is_none_or(|s| s.is_finite() && s > 0.0) {
        anyhow::bail!("--duration-s must be a positive number of seconds");
    }
    let port = Arc::new(SocketCanPort::open(&cli.bus)?);
    let hub = Hub::start(port, &cli.bus, cli.listen)?;
    ctrlc::set_handler(|| SIGNALLED.store(true, Ordering::SeqCst))?;
    let until = cli.duration_s.map(|s| std::time::Instant::now() + Duration::from_secs_f64(s));
    while !SIGNALLED.load(Ordering::Relaxed) && until.is_none_or(|end| std::time::Instant::now() < end) {
        std::thread::sleep(Duration::from_millis(50));
    }
    drop(hub);
    Ok(())
}

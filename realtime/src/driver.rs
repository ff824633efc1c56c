//! One core on one thread: ticks at absolute deadlines `k·T`, frames handled as they arrive in
//! between (a drive answers SYNC at once, not at its next tick), everything the core wants sent
//! sent right away.
//!
//! Each SocketCAN port has a reader thread that hands frames over a channel; the core thread
//! waits on that channel until shortly before its deadline, then sleeps the rest of the way on
//! the absolute clock, so its tick starts within the clock's jitter, not the channel's.

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc;
use std::time::Duration;

use cmor_bus::Received;
use cmor_protocol::Frame;

use crate::deadline::AbsoluteClock;
use crate::timing::{TimingFigures, TimingRecorder};
use cmor_bus::{FrameTransport, TransportError};

/// How long before a deadline the core stops waiting for frames and sleeps on the clock.
const APPROACH: Duration = Duration::from_micros(300);
/// Reader threads look at the stop flag this often.
const READER_POLL: Duration = Duration::from_millis(20);

/// What a real-time driver needs of a core; the controller and the emulator implement it in
/// their binaries. `bus` indexes the ports the driver was given.
pub trait PeriodicCore {
    /// The period's tick at `now` (run time).
    fn tick(&mut self, now: Duration);
    /// A frame received on the port `bus` at `now`.
    fn handle(&mut self, bus: usize, frame: &Frame, now: Duration);
    /// The next frame to send, and the port to send it on.
    fn poll_transmit(&mut self) -> Option<(usize, Frame)>;
}

/// One bus the core is on.
#[derive(Debug, Clone)]
pub struct BusPort {
    /// The bus, shared by the driver's thread and the port's reader thread.
    pub port: Arc<dyn FrameTransport>,
}

/// A frame as a reader thread received it.
#[derive(Debug, Clone, Copy)]
pub struct Incoming {
    /// The port it came in on.
    pub bus: usize,
    /// The frame.
    pub frame: Frame,
}

fn start_readers(
    ports: &[BusPort],
    stop: &Arc<AtomicBool>,
) -> (mpsc::Receiver<Result<Incoming, TransportError>>, Vec<std::thread::JoinHandle<()>>) {
    let (sender, receiver) = mpsc::channel();
    let readers = ports
        .iter()
        .enumerate()
        .map(|(bus, port)| {
            let (port, sender, stop) = (Arc::clone(&port.port), sender.clone(), Arc::clone(stop));
            std::thread::Builder::new()
                .name(format!("rx-{}", port.name()))
                .spawn(move || {
                    while !stop.load(Ordering::Relaxed) {
                        match port.receive(READER_POLL) {
                            Ok(Some(Received::Data(frame))) => {
                                if sender.send(Ok(Incoming { bus, frame })).is_err() {
                                    return;
                                }
                            }
                            Ok(Some(Received::Remote { id })) => tracing::debug!(%id, "remote frame ignored"),
                            Ok(Some(Received::Error { class })) => tracing::warn!(class, "CAN error frame"),
                            Ok(None) => {}
                            Err(error) => {
                                let _ = sender.send(Err(error));
                                return;
                            }
                        }
                    }
                })
                .expect("a reader thread starts")
        })
        .collect();
    (receiver, readers)
}

/// Run `core` at `period` until `stop` is set (or `until` has passed); returns its timing.
/// A core that has something to do before it stops (the controller's quick stop) sets `stop`
/// itself when done.
pub fn run(
    core: &mut impl PeriodicCore,
    ports: &[BusPort],
    period: Duration,
    stop: &Arc<AtomicBool>,
    until: Option<Duration>,
) -> Result<TimingFigures, TransportError> {
    // Linux lets a normal thread's timers fire up to 50 µs late to batch wake-ups; a control
    // loop wants its deadline.
    if let Err(error) = nix::sys::prctl::set_timerslack(1) {
        tracing::warn!("timer slack stays at its default: {error}");
    }
    let clock = AbsoluteClock::start();
    let (incoming, readers) = start_readers(ports, stop);
    let mut timing = TimingRecorder::new(period);
    let mut next = Duration::ZERO;
    let mut failure = None;
    let send_all = |core: &mut dyn PeriodicCore, timing: &mut TimingRecorder| -> Result<(), TransportError> {
        while let Some((bus, frame)) = core.poll_transmit() {
            ports[bus].port.send(&frame)?;
            timing.sent();
        }
        Ok(())
    };
    let core: &mut dyn PeriodicCore = core;
    'cycles: loop {
        if stop.load(Ordering::Relaxed) || until.is_some_and(|end| next > end) {
            break;
        }
        // Frames until shortly before the deadline.
        loop {
            let now = clock.now();
            if now + APPROACH >= next {
                break;
            }
            match incoming.recv_timeout(next - APPROACH - now) {
                Ok(Ok(Incoming { bus, frame })) => {
                    timing.received();
                    core.handle(bus, &frame, clock.now());
                    if let Err(error) = send_all(core, &mut timing) {
                        failure = Some(error);
                        break 'cycles;
                    }
                }
                Ok(Err(error)) => {
                    failure = Some(error);
                    break 'cycles;
                }
                Err(mpsc::RecvTimeoutError::Timeout) => {}
                Err(mpsc::RecvTimeoutError::Disconnected) => break 'cycles,
            }
        }
        clock.sleep_until(next);
        let started = clock.now();
        core.tick(started);
        // Frames that came in during the approach are handled after the tick. A reader's
        // error ends the run with it: that reader has exited, and the bus would be deaf.
        loop {
            match incoming.try_recv() {
                Ok(Ok(Incoming { bus, frame })) => {
                    timing.received();
                    core.handle(bus, &frame, clock.now());
                }
                Ok(Err(error)) => {
                    failure = Some(error);
                    break 'cycles;
                }
                Err(mpsc::TryRecvError::Empty) => break,
                Err(mpsc::TryRecvError::Disconnected) => break 'cycles,
            }
        }
        if let Err(error) = send_all(core, &mut timing) {
            failure = Some(error);
            break;
        }
        timing.cycle(started.saturating_sub(next), clock.now() - started);
        next += period;
        // A cycle that began a period or more late skips the deadlines it missed.
        let now = clock.now();
        while next + period <= now {
            next += period;
        }
    }
    stop.store(true, Ordering::Relaxed);
    for reader in readers {
        let _ = reader.join();
    }
    match failure {
        Some(error) => Err(error),
        None => Ok(timing.figures(clock.now())),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A port whose reader fails once, right away (a bus that went down).
    #[derive(Debug)]
    struct FailingPort;

    impl FrameTransport for FailingPort {
        fn name(&self) -> &str {
            "failing"
        }
        fn send(&self, _frame: &Frame) -> Result<(), TransportError> {
            Ok(())
        }
        fn receive(&self, _timeout: Duration) -> Result<Option<Received>, TransportError> {
            Err(TransportError::Disconnected { bus: "failing".into() })
        }
    }

    #[derive(Debug, Default)]
    struct Idle {
        ticks: u32,
    }

    impl PeriodicCore for Idle {
        fn tick(&mut self, _now: Duration) {
            self.ticks += 1;
        }
        fn handle(&mut self, _bus: usize, _frame: &Frame, _now: Duration) {}
        fn poll_transmit(&mut self) -> Option<(usize, Frame)> {
            None
        }
    }

    #[test]
    fn a_reader_that_fails_ends_the_run_with_its_error_instead_of_going_deaf() {
        let ports = [BusPort { port: Arc::new(FailingPort) }];
        let stop = Arc::new(AtomicBool::new(false));
        let mut core = Idle::default();
        let result = run(&mut core, &ports, Duration::from_millis(1), &stop, Some(Duration::from_secs(2)));
        let error = result.expect_err("the reader's error ends the run");
        assert!(error.to_string().contains("failing"), "{error}");
        assert!(core.ticks < 100, "ran {} cycles deaf", core.ticks);
    }
}

//! An in-memory CAN bus between two ends (host and OBU), implementing the `embedded-can`
//! blocking traits, with seeded faults: frames dropped, duplicated and reordered on the bus.
//! This kernel has no AF_CAN, so the CAN path of the session is tested here.

use std::collections::VecDeque;
use std::sync::{Arc, Condvar, Mutex, PoisonError};
use std::time::Duration;

use embedded_can::{ErrorKind, Frame, Id};
use rand::Rng;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

/// A CAN or CAN FD frame on the in-memory bus (up to 64 data bytes).
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct BusFrame {
    id: Id,
    data: Vec<u8>,
    remote: bool,
}

impl Frame for BusFrame {
    fn new(id: impl Into<Id>, data: &[u8]) -> Option<Self> {
        (data.len() <= 64).then(|| BusFrame {
            id: id.into(),
            data: data.to_vec(),
            remote: false,
        })
    }
    fn new_remote(id: impl Into<Id>, dlc: usize) -> Option<Self> {
        (dlc <= 8).then(|| BusFrame {
            id: id.into(),
            data: vec![0; dlc],
            remote: true,
        })
    }
    fn is_extended(&self) -> bool {
        matches!(self.id, Id::Extended(_))
    }
    fn is_remote_frame(&self) -> bool {
        self.remote
    }
    fn id(&self) -> Id {
        self.id
    }
    fn dlc(&self) -> usize {
        self.data.len()
    }
    fn data(&self) -> &[u8] {
        &self.data
    }
}

/// Why a bus operation failed.
#[derive(Clone, Copy, Debug, PartialEq, Eq, thiserror::Error)]
pub enum BusError {
    /// Nothing arrived within the end's receive timeout.
    #[error("no CAN frame within the receive timeout")]
    Timeout,
}

impl embedded_can::Error for BusError {
    fn kind(&self) -> ErrorKind {
        ErrorKind::Other
    }
}

/// Fault probabilities per transmitted frame.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct BusFaults {
    /// The frame is not delivered.
    pub drop: f64,
    /// The frame is delivered twice.
    pub dup: f64,
    /// The frame overtakes the one queued before it.
    pub reorder: f64,
}

/// What the faults did.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct BusCounts {
    /// Frames transmitted.
    pub sent: u64,
    /// Dropped.
    pub dropped: u64,
    /// Duplicated.
    pub duplicated: u64,
    /// Reordered.
    pub reordered: u64,
}

struct Shared {
    /// Frames waiting for end 0 and end 1.
    queues: [VecDeque<BusFrame>; 2],
    faults: BusFaults,
    rng: ChaCha8Rng,
    counts: BusCounts,
}

/// One end of the bus.
#[derive(Clone)]
pub struct BusEnd {
    shared: Arc<(Mutex<Shared>, Condvar)>,
    side: usize,
    timeout: Duration,
}

/// A bus with two ends; each end's receive gives up after `timeout`.
pub fn bus(faults: BusFaults, seed: u64, timeout: Duration) -> (BusEnd, BusEnd) {
    let shared = Arc::new((
        Mutex::new(Shared {
            queues: [VecDeque::new(), VecDeque::new()],
            faults,
            rng: ChaCha8Rng::seed_from_u64(seed),
            counts: BusCounts::default(),
        }),
        Condvar::new(),
    ));
    let end = |side| BusEnd {
        shared: Arc::clone(&shared),
        side,
        timeout,
    };
    (end(0), end(1))
}

impl BusEnd {
    /// What the faults have done so far (both directions).
    pub fn counts(&self) -> BusCounts {
        let (lock, _) = &*self.shared;
        lock.lock().unwrap_or_else(PoisonError::into_inner).counts
    }
}

impl embedded_can::blocking::Can for BusEnd {
    type Frame = BusFrame;
    type Error = BusError;

    fn transmit(&mut self, frame: &BusFrame) -> Result<(), BusError> {
        let (lock, ready) = &*self.shared;
        let mut s = lock.lock().unwrap_or_else(PoisonError::into_inner);
        let (drop, dup, reorder) = (s.rng.gen::<f64>(), s.rng.gen::<f64>(), s.rng.gen::<f64>());
        let faults = s.faults;
        s.counts.sent += 1;
        if drop < faults.drop {
            s.counts.dropped += 1;
            return Ok(());
        }
        let copies = if dup < faults.dup {
            s.counts.duplicated += 1;
            2
        } else {
            1
        };
        let swap = reorder < faults.reorder;
        let queue = &mut s.queues[1 - self.side];
        let overtakes = swap && !queue.is_empty();
        for _ in 0..copies {
            if overtakes {
                let at = queue.len() - 1;
                queue.insert(at, frame.clone());
            } else {
                queue.push_back(frame.clone());
            }
        }
        if overtakes {
            s.counts.reordered += 1;
        }
        ready.notify_all();
        Ok(())
    }

    fn receive(&mut self) -> Result<BusFrame, BusError> {
        let (lock, ready) = &*self.shared;
        let s = lock.lock().unwrap_or_else(PoisonError::into_inner);
        let (mut s, _) = ready
            .wait_timeout_while(s, self.timeout, |s| s.queues[self.side].is_empty())
            .unwrap_or_else(PoisonError::into_inner);
        s.queues[self.side].pop_front().ok_or(BusError::Timeout)
    }
}

/// An OBU session on a thread, served on `end` of an in-memory bus until `stop` is set and the
/// bus is quiet for the end's timeout: the CAN path of `civs hil --transport can --can-iface
/// mem` and of the tests. The OBU asks for blocks of `block_size` consecutive frames (0: all).
/// The thread returns the session's counters; an error if the thread cannot be started.
pub fn spawn_obu(
    blob: Arc<Vec<u8>>,
    format: civs_firmware::wire::isotp::CanFormat,
    mut end: BusEnd,
    ids: (Id, Id),
    block_size: u8,
    float_check: bool,
    stop: Arc<std::sync::atomic::AtomicBool>,
) -> std::io::Result<std::thread::JoinHandle<Result<civs_firmware::wire::ObuCounters, String>>> {
    use civs_firmware::obu::can::{CanLink, CanLinkError};
    use civs_firmware::obu::Session;
    use civs_firmware::policy::Decision;
    // The session (about 540 kB on the host: `Decision`'s prepared weights and the inbox) and
    // its constructors' temporaries live on this thread's stack before they are boxed.
    let builder = std::thread::Builder::new()
        .name("civs-obu-can".into())
        .stack_size(OBU_THREAD_STACK);
    let spawned = builder.spawn(move || {
        let mut decision =
            Decision::from_blob(civs_firmware::config::ObuConfig::PAPER, blob.as_slice())
                .map_err(|e| e.to_string())?;
        decision.set_float_check(float_check);
        let mut session: Box<Session<'_>> = Box::new(Session::new(decision));
        let (host_to_obu, obu_to_host) = ids;
        let mut link =
            CanLink::new(format, host_to_obu, obu_to_host).with_flow_control(block_size, 0);
        let mut delay = |us: u32| std::thread::sleep(Duration::from_micros(u64::from(us)));
        loop {
            match link.poll(&mut session, &mut end, &mut delay) {
                Err(CanLinkError::Bus(BusError::Timeout))
                    if stop.load(std::sync::atomic::Ordering::SeqCst) =>
                {
                    break
                }
                // Quiet, a refused flow control: counted where it applies; the OBU goes on.
                Ok(()) | Err(_) => {}
            }
        }
        Ok(*session.counters())
    });
    spawned
}

/// Stack of a thread that runs an OBU session: four times what the session needs.
const OBU_THREAD_STACK: usize = 4 << 20;

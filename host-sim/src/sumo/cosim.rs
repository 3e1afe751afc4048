//! TraCI co-simulation: SUMO as a child process, running ahead of the simulation.
//!
//! [`TraciTraffic::launch`] starts
//! `sumo -n NET -r ROUTES --remote-port P --step-length 0.1 --seed S --no-step-log true
//! --quit-on-end true` on a free loopback port (found by binding port 0), connects with retries,
//! checks the API version, and subscribes to every vehicle's and every person's variables with two
//! context subscriptions around one edge, their range beyond any network ([`CONTEXT_RANGE_M`]):
//! each step's reply holds every road user on the road, so the agents of step *k* are exactly the
//! road users SUMO has in its *k*-th step — the same set its FCD output writes for time
//! `(k − 1) · step`. Vehicles report position, angle, speed and acceleration every step, persons
//! position, angle and speed; length, width and (vehicles) vClass are read once, with get
//! commands, in the step a road user first appears. One subscription per road user, made as it
//! departs, gives the same road users and values step by step (checked with parking, stops,
//! riding persons and teleports) but costs SUMO about twice as much CPU per road user.
//!
//! **Running ahead.** The simulation never changes SUMO's traffic, so SUMO need not wait for it:
//! a reader thread steps SUMO, parses its replies and queues the ticks' agents, at most
//! [`SumoOptions::ahead`] ticks ahead of [`TrafficSource::step`], which takes them from the queue.
//! The thread sends the get commands for a step's newcomers in one message with the next
//! `simulationStep`, before it (SUMO answers a message's commands in order): one exchange per
//! step, and the same values as asking in an exchange of their own. With `ahead = 0` each
//! [`TrafficSource::step`] exchanges with SUMO itself, in lock-step (two exchanges on a step with
//! newcomers); the agents are the same bit for bit (tested). [`SumoOptions::max_steps`] (a
//! run sets it to its ticks) keeps SUMO from stepping past the end of the run, so outputs SUMO
//! writes itself (`--fcd-output`) cover the same steps either way.
//!
//! Failures: SUMO exiting (status and the tail of its stderr), a reply not arriving within
//! [`SumoOptions::reply_timeout`], or a malformed reply each end the run with a [`SumoError`], at
//! the tick they happen in whichever mode. SUMO's stderr goes to [`SumoOptions::log`] when given
//! (`civs simulate` keeps it as `sumo.log` in the run's folder) and its warnings are counted
//! ([`TrafficSource::finish`] says how many). The child is killed and reaped, and the generated
//! trips removed, when the [`TraciTraffic`] is dropped, when its start fails, and on SIGINT,
//! SIGTERM and SIGHUP once [`clean_up_on_signals`](super::clean_up_on_signals) is installed.

use std::collections::{HashMap, VecDeque};
use std::net::{Shutdown, TcpStream};
use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc::{Receiver, SyncSender};
use std::sync::Arc;
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use super::agents::{kind_of_vclass, AgentTracker, RawState};
use super::cleanup::{Leftovers, SumoChild};
use super::install::{find_sumo, SumoInstall};
use super::net::{first_edge, read_roads, NetInfo};
use super::process::{self, StderrTail};
use super::traci::{self, Command, Connection, Reply, SubscriptionResult, Value};
use super::trips::{write_random_trips, TripSpec};
use super::SumoError;
use crate::world::{Agent, AgentKind, TrafficError, TrafficSource};

/// Vehicle variables subscribed to: read every step.
const VEHICLE_VARS: [u8; 4] = [
    traci::VAR_POSITION,
    traci::VAR_ANGLE,
    traci::VAR_SPEED,
    traci::VAR_ACCELERATION,
];
/// Person variables subscribed to.
const PERSON_VARS: [u8; 3] = [traci::VAR_POSITION, traci::VAR_ANGLE, traci::VAR_SPEED];
/// Vehicle variables read once, in the step a vehicle first appears: its size and class do not
/// change (only a TraCI client changing its type could change them, and civs changes nothing).
const VEHICLE_FIXED: [u8; 3] = [traci::VAR_LENGTH, traci::VAR_WIDTH, traci::VAR_VEHICLECLASS];
/// Person variables read once, in the step a person first appears.
const PERSON_FIXED: [u8; 2] = [traci::VAR_LENGTH, traci::VAR_WIDTH];

/// The range of the context subscriptions, metres: beyond any network (SUMO networks are shifted
/// to start near the origin; a country is 10⁶ m across).
pub const CONTEXT_RANGE_M: f64 = 1e8;

/// Ticks SUMO may run ahead by default ([`SumoOptions::ahead`]).
pub const DEFAULT_AHEAD: usize = 16;

/// How to run SUMO.
#[derive(Clone, Debug)]
pub struct SumoOptions {
    /// The network (`-n`; `.net.xml` or `.net.xml.gz`).
    pub net: PathBuf,
    /// Route files (`-r`); when empty, random trips are generated from [`SumoOptions::trips`].
    pub routes: Vec<PathBuf>,
    /// What to generate when no route file is given.
    pub trips: TripSpec,
    /// Seed for SUMO (`--seed`) and for generated trips.
    pub seed: u64,
    /// SUMO step, seconds (`--step-length`); the simulation's tick must equal it.
    pub step_s: f64,
    /// How long to wait for each TraCI reply.
    pub reply_timeout: Duration,
    /// How long to retry connecting after the start.
    pub connect_timeout: Duration,
    /// Extra SUMO arguments (e.g. `--fcd-output trace.xml`).
    pub extra_args: Vec<String>,
    /// The installation; `None` runs [`find_sumo`].
    pub install: Option<SumoInstall>,
    /// Where generated trips are written; `None` uses a fresh directory under the system temp
    /// directory, removed on drop.
    pub work_dir: Option<PathBuf>,
    /// Ticks SUMO may run ahead of [`TrafficSource::step`] (a reader thread fills a queue this
    /// long); 0 = lock-step, every step exchanging with SUMO in the caller's thread.
    pub ahead: usize,
    /// SUMO steps at most: asking for more ends the traffic. A run sets its tick count, so that
    /// SUMO running ahead stops where the run stops.
    pub max_steps: Option<u64>,
    /// A file for SUMO's stderr (its warnings and errors, line by line as it writes them),
    /// created or truncated; `None` keeps only the last lines, for error messages.
    pub log: Option<PathBuf>,
}

impl SumoOptions {
    /// Defaults for `net`: generated trips ([`TripSpec::default`]), seed 1, 0.1 s steps, a 10 s
    /// reply timeout, 30 s to accept the connection (SUMO may load a large network first;
    /// a SUMO that exits meanwhile is reported at once), [`DEFAULT_AHEAD`] ticks ahead, no step
    /// limit and no log file.
    pub fn new(net: impl Into<PathBuf>) -> Self {
        SumoOptions {
            net: net.into(),
            routes: Vec::new(),
            trips: TripSpec::default(),
            seed: 1,
            step_s: 0.1,
            reply_timeout: Duration::from_secs(10),
            connect_timeout: Duration::from_secs(30),
            extra_args: Vec::new(),
            install: None,
            work_dir: None,
            ahead: DEFAULT_AHEAD,
            max_steps: None,
            log: None,
        }
    }
}

impl SumoOptions {
    /// The arguments SUMO runs with on `routes`: the network, the routes, the step, the seed, no
    /// step log, with `traci_port` the TraCI server that quits at the end, `--ignore-route-errors`
    /// for generated trips (no [`routes`](Self::routes) given), then
    /// [`extra_args`](Self::extra_args). `civs bench sim` runs SUMO alone with the same (no port).
    pub fn sumo_args(&self, routes: &[PathBuf], traci_port: Option<u16>) -> Vec<String> {
        let routes: Vec<String> = routes.iter().map(|r| r.display().to_string()).collect();
        let mut args: Vec<String> = vec![
            "-n".into(),
            self.net.display().to_string(),
            "-r".into(),
            routes.join(","),
        ];
        if let Some(port) = traci_port {
            args.extend(["--remote-port".into(), port.to_string()]);
        }
        args.extend([
            "--step-length".into(),
            self.step_s.to_string(),
            "--seed".into(),
            self.seed.to_string(),
            "--no-step-log".into(),
            "true".into(),
        ]);
        if traci_port.is_some() {
            args.extend(["--quit-on-end".into(), "true".into()]);
        }
        if self.routes.is_empty() {
            args.extend(["--ignore-route-errors".into(), "true".into()]);
        }
        args.extend(self.extra_args.iter().cloned());
        args
    }
}

/// Why a step gave no agents.
enum Stop {
    /// SUMO ended the simulation, or the step limit was reached.
    Ended(String),
    /// Anything else.
    Failed(SumoError),
}

impl From<SumoError> for Stop {
    fn from(e: SumoError) -> Self {
        Stop::Failed(e)
    }
}

/// The road users seen for the first time in a step: `(person, their subscribed values)`.
type Newcomers = Vec<(bool, SubscriptionResult)>;

/// A road user's size and class, read in the step it first appears.
#[derive(Clone, Copy, Debug)]
struct Fixed {
    length: f64,
    width: f64,
    kind: AgentKind,
}

/// [`Fixed`] of every road user subscribed to, by SUMO id (vehicles and persons have separate
/// id spaces).
#[derive(Debug, Default)]
struct FixedTable {
    vehicles: HashMap<String, Fixed>,
    persons: HashMap<String, Fixed>,
}

impl FixedTable {
    fn of(&self, person: bool, id: &str) -> Option<&Fixed> {
        if person {
            self.persons.get(id)
        } else {
            self.vehicles.get(id)
        }
    }
}

/// The get command of a road user's domain, and the variables read once.
fn domain(person: bool) -> (u8, &'static [u8]) {
    if person {
        (traci::CMD_GET_PERSON_VARIABLE, &PERSON_FIXED)
    } else {
        (traci::CMD_GET_VEHICLE_VARIABLE, &VEHICLE_FIXED)
    }
}

/// Per newcomer, a get of each of its fixed variables.
fn newcomer_commands(newcomers: &Newcomers) -> Vec<Command> {
    let mut commands = Vec::new();
    for (person, sub) in newcomers {
        let (get, fixed) = domain(*person);
        commands.extend(fixed.iter().map(|&v| Command::get(get, v, &sub.object)));
    }
    commands
}

/// The TraCI side of a run: the connection, the child, and the agents' bookkeeping. Owned by
/// the reader thread when SUMO runs ahead.
struct Session {
    conn: Connection,
    child: SumoChild,
    stderr: StderrTail,
    reply_timeout: Duration,
    tracker: AgentTracker,
    step_s: f64,
    /// SUMO steps requested so far.
    steps: u64,
    max_steps: u64,
    /// Sizes and classes of the road users subscribed to.
    fixed: FixedTable,
    /// Running ahead: the last step's road users, waiting for its newcomers' first values, which
    /// come with the next step.
    carry: Option<(Vec<RawState>, Newcomers)>,
    /// Running ahead: complete ticks not handed out yet, and then why no more came.
    ready: VecDeque<Vec<RawState>>,
    failed: Option<Stop>,
}

impl Session {
    /// `getVersion` (API ≥ 20) and the context subscriptions around `edge`; returns SUMO's
    /// version.
    fn handshake(&mut self, edge: &str) -> Result<String, SumoError> {
        let reply = self.exchange(
            &[Command::bare(traci::CMD_GETVERSION)],
            traci::CMD_GETVERSION,
        )?;
        let mut r = Reply::new(&reply, traci::CMD_GETVERSION);
        r.status(traci::CMD_GETVERSION)?;
        r.command_length()?;
        let id = r.u8("getVersion response id")?;
        if id != traci::CMD_GETVERSION {
            return Err(r.malformed(format!("response id 0x{id:02x}, expected 0x00")));
        }
        let api = r.i32("API version")?;
        let version = r.string("version string")?;
        if api < 20 {
            return Err(SumoError::Refused {
                command: "getVersion (0x00)".into(),
                message: format!(
                    "TraCI API {api} ({version}) is older than the API 20 we speak (SUMO ≥ 1.14)"
                ),
            });
        }
        let subscriptions = [
            Command::subscribe_edge_context(
                edge,
                traci::CMD_GET_VEHICLE_VARIABLE,
                CONTEXT_RANGE_M,
                &VEHICLE_VARS,
            ),
            Command::subscribe_edge_context(
                edge,
                traci::CMD_GET_PERSON_VARIABLE,
                CONTEXT_RANGE_M,
                &PERSON_VARS,
            ),
        ];
        let name = traci::CMD_SUBSCRIBE_EDGE_CONTEXT;
        let reply = self.exchange(&subscriptions, name)?;
        let mut r = Reply::new(&reply, name);
        for _ in &subscriptions {
            r.status(name)?;
            r.context_subscription()?;
        }
        expect_end(&r)?;
        Ok(version)
    }

    /// One exchange, its failures named after `name`'s command; I/O failures become "SUMO
    /// exited" (with status and stderr) when the child has ended, a timeout when it is silent, a
    /// socket error otherwise.
    fn exchange(&mut self, commands: &[Command], name: u8) -> Result<Vec<u8>, SumoError> {
        match self.conn.exchange(commands) {
            Ok(bytes) => Ok(bytes.to_vec()),
            Err(e) => Err(process::diagnose(
                &self.child,
                &self.stderr,
                e,
                traci::command_name(name),
                self.reply_timeout,
            )),
        }
    }

    /// What a failure means: SUMO quits by itself (exit status 0) when its `--end` is reached.
    fn stop_of(&self, e: SumoError) -> Stop {
        match e {
            SumoError::Exited { .. } if self.child.try_wait().is_some_and(|s| s.success()) => {
                Stop::Ended("SUMO ended the simulation (exit status 0)".into())
            }
            e => Stop::Failed(e),
        }
    }

    fn limit_reached(&self) -> Stop {
        Stop::Ended(format!("the {} steps asked for are done", self.max_steps))
    }

    /// Lock-step: one SUMO step, then the subscription of its newcomers, then the agents.
    fn next_lockstep(&mut self) -> Result<Vec<Agent>, Stop> {
        if self.steps >= self.max_steps {
            return Err(self.limit_reached());
        }
        let reply = self
            .exchange(&[Command::simulation_step(0.0)], traci::CMD_SIMSTEP)
            .map_err(|e| self.stop_of(e))?;
        self.steps += 1;
        let mut r = Reply::new(&reply, traci::CMD_SIMSTEP);
        let (mut states, newcomers) = read_step(&mut r, &self.fixed)?;
        expect_end(&r)?;
        if !newcomers.is_empty() {
            let name = domain(newcomers[0].0).0;
            let reply = self
                .exchange(&newcomer_commands(&newcomers), name)
                .map_err(|e| self.stop_of(e))?;
            let mut r = Reply::new(&reply, name);
            read_first_values(&mut r, &newcomers, &mut self.fixed, &mut states)?;
            expect_end(&r)?;
        }
        Ok(self.tracker.update(states, self.step_s).to_vec())
    }

    /// Running ahead: the next complete tick.
    fn next_ahead(&mut self) -> Result<Vec<Agent>, Stop> {
        loop {
            if let Some(states) = self.ready.pop_front() {
                return Ok(self.tracker.update(states, self.step_s).to_vec());
            }
            if let Some(stop) = self.failed.take() {
                return Err(stop);
            }
            if let Err(stop) = self.exchange_ahead() {
                self.failed = Some(stop);
            }
        }
    }

    /// One message: the last step's newcomers' subscriptions, then the next step (within the
    /// limit). The ticks it completes are queued in `ready` before any error is returned.
    fn exchange_ahead(&mut self) -> Result<(), Stop> {
        let step = self.steps < self.max_steps;
        let (mut states, newcomers) = self.carry.take().unwrap_or_default();
        let carried = !newcomers.is_empty();
        if !carried && !step {
            return Err(self.limit_reached());
        }
        let mut commands = newcomer_commands(&newcomers);
        if step {
            commands.push(Command::simulation_step(0.0));
        }
        let name = if step {
            traci::CMD_SIMSTEP
        } else {
            domain(newcomers[0].0).0
        };
        let reply = self
            .exchange(&commands, name)
            .map_err(|e| self.stop_of(e))?;
        let mut r = Reply::new(&reply, name);
        if carried {
            read_first_values(&mut r, &newcomers, &mut self.fixed, &mut states)?;
            self.ready.push_back(states);
        }
        if step {
            self.steps += 1;
            r.set_command(traci::CMD_SIMSTEP);
            let (states, newcomers) = read_step(&mut r, &self.fixed)?;
            if newcomers.is_empty() {
                self.ready.push_back(states);
            } else {
                self.carry = Some((states, newcomers));
            }
        }
        expect_end(&r)?;
        Ok(())
    }

    /// Ask SUMO to close (it then flushes outputs such as an `--fcd-output`) and give it
    /// [`CLOSE_GRACE`] to exit.
    fn close(&mut self) {
        if self.child.try_wait().is_some() {
            return;
        }
        if self
            .conn
            .send_only(&[Command::bare(traci::CMD_CLOSE)])
            .is_err()
        {
            return;
        }
        let start = Instant::now();
        while start.elapsed() < CLOSE_GRACE && self.child.try_wait().is_none() {
            std::thread::sleep(Duration::from_millis(5));
        }
    }
}

/// A simulation-step reply: the states of the road users seen before, and the newcomers.
fn read_step(
    r: &mut Reply<'_>,
    fixed: &FixedTable,
) -> Result<(Vec<RawState>, Newcomers), SumoError> {
    r.status(traci::CMD_SIMSTEP)?;
    let n = r.i32("subscription count")?;
    let mut states = Vec::new();
    let mut newcomers = Vec::new();
    for _ in 0..n {
        // The fast path reads a well-formed context as it is expected to be; on anything else
        // it leaves no trace, and the context is read again below, which finds the same states
        // or reports the same error at the same byte as without the fast path.
        let (at, kept, new) = (r.position(), states.len(), newcomers.len());
        if read_context_fast(r, fixed, &mut states, &mut newcomers).is_some() {
            continue;
        }
        r.seek(at);
        states.truncate(kept);
        newcomers.truncate(new);
        let context = r.context_subscription()?;
        let person = match context.domain {
            traci::CMD_GET_VEHICLE_VARIABLE => false,
            traci::CMD_GET_PERSON_VARIABLE => true,
            other => {
                return Err(r.malformed(format!(
                    "a context subscription of domain 0x{other:02x} (we subscribe 0xa4, 0xae)"
                )))
            }
        };
        for sub in context.objects {
            match fixed.of(person, &sub.object) {
                Some(f) => states.extend(raw_state(&sub, person, f).map_err(|d| r.malformed(d))?),
                None => newcomers.push((person, sub)),
            }
        }
    }
    Ok((states, newcomers))
}

/// One edge-context subscription response as [`Reply::context_subscription`] and [`raw_state`]
/// read it, for a reply as SUMO sends it: every variable with status 0 and the type its id
/// implies. Nothing is allocated for a road user seen before but its name (no
/// [`SubscriptionResult`], no [`Value`]s): about half the reader thread's time (profile of the
/// co-simulation of 202 road users, 2026-12-17). `None` at the first thing it does not expect
/// (another domain, another variable or type, an error status, a value [`raw_state`] refuses, a
/// short reply), with the states and newcomers already appended left for the caller to drop.
fn read_context_fast(
    r: &mut Reply<'_>,
    fixed: &FixedTable,
    states: &mut Vec<RawState>,
    newcomers: &mut Newcomers,
) -> Option<()> {
    const WHAT: &str = "context subscription";
    r.command_length().ok()?;
    let response = r.u8(WHAT).ok()?;
    if response != traci::CMD_SUBSCRIBE_EDGE_CONTEXT.wrapping_add(traci::RESPONSE_OFFSET) {
        return None;
    }
    r.str(WHAT).ok()?;
    let person = match r.u8(WHAT).ok()? {
        traci::CMD_GET_VEHICLE_VARIABLE => false,
        traci::CMD_GET_PERSON_VARIABLE => true,
        _ => return None,
    };
    let n = r.u8(WHAT).ok()?;
    let count = usize::try_from(r.i32(WHAT).ok()?)
        .ok()
        .filter(|&c| c <= r.remaining() / 4)?;
    for _ in 0..count {
        let at = r.position();
        let name = r.str(WHAT).ok()?;
        let Some(f) = fixed.of(person, name) else {
            // A newcomer: kept whole, as the general reader keeps it.
            r.seek(at);
            newcomers.push((person, r.context_object(response, n).ok()?));
            continue;
        };
        let mut v = Variables::default();
        for _ in 0..n {
            let var = r.u8(WHAT).ok()?;
            let status = r.u8(WHAT).ok()?;
            let tag = r.u8(WHAT).ok()?;
            if status != 0 {
                return None;
            }
            match (var, tag) {
                (traci::VAR_POSITION, traci::TYPE_POSITION_2D) => {
                    v.position = (r.f64(WHAT).ok()?, r.f64(WHAT).ok()?);
                }
                (traci::VAR_ANGLE, traci::TYPE_DOUBLE) => v.angle_deg = r.f64(WHAT).ok()?,
                (traci::VAR_SPEED, traci::TYPE_DOUBLE) => v.speed = r.f64(WHAT).ok()?,
                (traci::VAR_ACCELERATION, traci::TYPE_DOUBLE) => {
                    v.acceleration = Some(r.f64(WHAT).ok()?);
                }
                _ => return None,
            }
        }
        states.extend(v.state(name, person, f).ok()?);
    }
    Some(())
}

/// The answers to [`newcomer_commands`]: each newcomer's fixed variables, recorded in `fixed`;
/// its state appended to `states`.
fn read_first_values(
    r: &mut Reply<'_>,
    newcomers: &Newcomers,
    fixed: &mut FixedTable,
    states: &mut Vec<RawState>,
) -> Result<(), SumoError> {
    for (person, sub) in newcomers {
        let (get, vars) = domain(*person);
        let id = &sub.object;
        let mut f = Fixed {
            length: f64::NAN,
            width: f64::NAN,
            kind: if *person {
                AgentKind::Pedestrian
            } else {
                AgentKind::Car
            },
        };
        for &var in vars {
            r.status(get)?;
            match (var, r.get_response(get, var, id)?) {
                (traci::VAR_LENGTH, Value::Double(v)) => f.length = v,
                (traci::VAR_WIDTH, Value::Double(v)) => f.width = v,
                (traci::VAR_VEHICLECLASS, Value::Str(c)) => f.kind = kind_of_vclass(&c),
                (var, other) => {
                    return Err(r.malformed(format!(
                        "variable 0x{var:02x} of `{id}` is {other:?}, not the expected type"
                    )))
                }
            }
        }
        for (name, v) in [("length", f.length), ("width", f.width)] {
            if !v.is_finite() {
                return Err(r.malformed(format!("`{id}` has no finite {name} ({v})")));
            }
        }
        let table = if *person {
            &mut fixed.persons
        } else {
            &mut fixed.vehicles
        };
        table.insert(id.clone(), f);
        states.extend(raw_state(sub, *person, &f).map_err(|d| r.malformed(d))?);
    }
    Ok(())
}

fn expect_end(r: &Reply<'_>) -> Result<(), SumoError> {
    if r.remaining() != 0 {
        return Err(r.malformed(format!(
            "{} bytes after the last subscription",
            r.remaining()
        )));
    }
    Ok(())
}

/// The reader thread's end of the queue.
type Tick = Result<Vec<Agent>, Stop>;

/// The reader thread: steps SUMO into `tx` until a failure, the limit, or `stop`; hands the
/// session back for closing.
fn read_ahead(mut session: Session, tx: SyncSender<Tick>, stop: Arc<AtomicBool>) -> Session {
    while !stop.load(Ordering::Acquire) {
        let tick = session.next_ahead();
        let last = tick.is_err();
        if tx.send(tick).is_err() || last {
            break;
        }
    }
    session
}

/// Where the ticks come from.
enum Source {
    /// Lock-step, in the caller's thread.
    LockStep(Box<Session>),
    /// The reader thread's queue.
    Ahead {
        rx: Receiver<Tick>,
        stop: Arc<AtomicBool>,
        thread: JoinHandle<Session>,
    },
    /// Closed.
    Closed,
}

/// SUMO over TraCI as a [`TrafficSource`].
pub struct TraciTraffic {
    source: Source,
    agents: Vec<Agent>,
    step_s: f64,
    /// Ticks handed out.
    steps: u64,
    version: String,
    child: SumoChild,
    stderr: StderrTail,
    /// A handle on the TraCI socket, to wake a reader thread stuck on a hung SUMO.
    socket: Option<TcpStream>,
    /// Dropped last: kills and reaps the child, removes the generated trips.
    _leftovers: Leftovers,
}

impl TraciTraffic {
    /// Start SUMO and connect to it; without route files, random trips are generated for the
    /// network (read for that).
    pub fn launch(opts: &SumoOptions) -> Result<TraciTraffic, SumoError> {
        Self::launch_on(opts, None)
    }

    /// [`TraciTraffic::launch`] with the network already read (for random trips; `None` reads it
    /// when trips are to be generated).
    pub fn launch_on(opts: &SumoOptions, net: Option<&NetInfo>) -> Result<TraciTraffic, SumoError> {
        let install = match &opts.install {
            Some(i) => i.clone(),
            None => find_sumo()?,
        };
        process::require_file(&opts.net)?;
        for r in &opts.routes {
            process::require_file(r)?;
        }
        let leftovers = Leftovers::new();
        let routes = match net {
            Some(net) if opts.routes.is_empty() => vec![write_trips(opts, net, &leftovers)?],
            None if opts.routes.is_empty() => {
                vec![write_trips(opts, &read_roads(&opts.net)?, &leftovers)?]
            }
            _ => opts.routes.clone(),
        };
        let port = process::free_port()?;
        let args = opts.sumo_args(&routes, Some(port));
        let (child, stderr) = process::spawn(&install, &args, opts.log.as_deref(), &leftovers)?;
        // On an error from here on, `leftovers` kills and reaps the child.
        let stream = process::connect(&child, port, opts.connect_timeout, &stderr)?;
        stream
            .set_read_timeout(Some(opts.reply_timeout))
            .map_err(|source| SumoError::Socket {
                command: "setup".into(),
                source,
            })?;
        let socket = stream.try_clone().ok();
        let mut session = Session {
            conn: Connection::new(stream),
            child: child.clone(),
            stderr: stderr.clone(),
            reply_timeout: opts.reply_timeout,
            tracker: AgentTracker::default(),
            step_s: opts.step_s,
            steps: 0,
            max_steps: opts.max_steps.unwrap_or(u64::MAX),
            fixed: FixedTable::default(),
            carry: None,
            ready: VecDeque::new(),
            failed: None,
        };
        let edge = match net {
            Some(net) => net
                .edges
                .first()
                .map(|e| e.id.clone())
                .ok_or_else(|| SumoError::Net {
                    path: opts.net.clone(),
                    detail: "the network has no normal edge".into(),
                })?,
            None => first_edge(&opts.net)?,
        };
        let version = session.handshake(&edge)?;
        let source = if opts.ahead == 0 {
            Source::LockStep(Box::new(session))
        } else {
            let (tx, rx) = std::sync::mpsc::sync_channel(opts.ahead);
            let stop = Arc::new(AtomicBool::new(false));
            let flag = stop.clone();
            let thread = std::thread::Builder::new()
                .name("sumo-traci".into())
                .spawn(move || read_ahead(session, tx, flag))
                .map_err(|source| SumoError::Socket {
                    command: "starting the TraCI reader thread".into(),
                    source,
                })?;
            Source::Ahead { rx, stop, thread }
        };
        Ok(TraciTraffic {
            source,
            agents: Vec::new(),
            step_s: opts.step_s,
            steps: 0,
            version,
            child,
            stderr,
            socket,
            _leftovers: leftovers,
        })
    }

    /// The SUMO process id (to watch it, or to stop it from outside).
    pub fn sumo_pid(&self) -> u32 {
        self.child.id()
    }

    /// SUMO's version string from `getVersion`, e.g. `SUMO 1.28.0`.
    pub fn sumo_version(&self) -> &str {
        &self.version
    }

    /// SUMO's warnings so far (lines of its stderr starting with `Warning:`).
    pub fn sumo_warnings(&self) -> usize {
        self.stderr.warnings()
    }

    /// Stop stepping and ask SUMO to close; the reader thread, if any, is stopped first (woken
    /// by shutting the socket if SUMO hangs).
    fn close(&mut self) {
        let session = match std::mem::replace(&mut self.source, Source::Closed) {
            Source::LockStep(session) => Some(*session),
            Source::Ahead { rx, stop, thread } => {
                stop.store(true, Ordering::Release);
                // A thread blocked on the full queue wakes with an error.
                drop(rx);
                let start = Instant::now();
                while !thread.is_finished() && start.elapsed() < CLOSE_GRACE {
                    std::thread::sleep(Duration::from_millis(1));
                }
                if !thread.is_finished() {
                    if let Some(s) = &self.socket {
                        let _ = s.shutdown(Shutdown::Both);
                    }
                }
                thread.join().ok()
            }
            Source::Closed => None,
        };
        if let Some(mut session) = session {
            session.close();
        }
    }
}

/// The raw state in one vehicle or person subscription result, with the size and class read at
/// its first appearance; `None` while the road user is off the road (teleporting, parked off-lane, or
/// riding inside a vehicle): SUMO then reports [`traci::INVALID_DOUBLE`] as its position, and its
/// FCD output omits it too.
fn raw_state(
    sub: &SubscriptionResult,
    person: bool,
    fixed: &Fixed,
) -> Result<Option<RawState>, String> {
    let mut v = Variables::default();
    for (var, value) in &sub.values {
        match (*var, value) {
            (traci::VAR_POSITION, Value::Position(x, y)) => v.position = (*x, *y),
            (traci::VAR_ANGLE, Value::Double(a)) => v.angle_deg = *a,
            (traci::VAR_SPEED, Value::Double(a)) => v.speed = *a,
            (traci::VAR_ACCELERATION, Value::Double(a)) => v.acceleration = Some(*a),
            (var, Value::Error(msg)) => {
                return Err(format!(
                    "SUMO could not give variable 0x{var:02x} of `{}`: {msg}",
                    sub.object
                ))
            }
            (var, other) => {
                return Err(format!(
                    "variable 0x{var:02x} of `{}` is {other:?}, not the expected type",
                    sub.object
                ))
            }
        }
    }
    v.state(&sub.object, person, fixed)
}

/// A road user's subscribed values, as read (NaN or `None` for a variable not sent).
struct Variables {
    position: (f64, f64),
    angle_deg: f64,
    speed: f64,
    acceleration: Option<f64>,
}

impl Default for Variables {
    fn default() -> Self {
        Variables {
            position: (f64::NAN, f64::NAN),
            angle_deg: f64::NAN,
            speed: f64::NAN,
            acceleration: None,
        }
    }
}

impl Variables {
    /// The state of road user `name`; `None` when SUMO reports no position (a vehicle not on
    /// the road); an error naming what is missing.
    fn state(self, name: &str, person: bool, fixed: &Fixed) -> Result<Option<RawState>, String> {
        let (x, y) = self.position;
        for (what, v) in [
            ("position", x),
            ("angle", self.angle_deg),
            ("speed", self.speed),
        ] {
            if !v.is_finite() {
                return Err(format!("the subscription of `{name}` has no {what}"));
            }
        }
        if x <= traci::INVALID_DOUBLE || y <= traci::INVALID_DOUBLE {
            return Ok(None);
        }
        Ok(Some(RawState {
            person,
            name: name.to_string(),
            x,
            y,
            angle_deg: self.angle_deg,
            speed: self.speed,
            acceleration: self.acceleration,
            kind: fixed.kind,
            length: fixed.length,
            width: fixed.width,
        }))
    }
}

impl TrafficSource for TraciTraffic {
    fn step(&mut self, dt_s: f32) -> Result<&[Agent], TrafficError> {
        if (f64::from(dt_s) - self.step_s).abs() > 1e-6 {
            return Err(SumoError::StepMismatch {
                source_name: "TraCI",
                have_s: self.step_s,
                asked_s: f64::from(dt_s),
            }
            .into());
        }
        let tick = match &mut self.source {
            Source::LockStep(session) => session.next_lockstep(),
            Source::Ahead { rx, .. } => rx.recv().unwrap_or_else(|_| {
                Err(Stop::Failed(SumoError::Socket {
                    command: "reading ahead".into(),
                    source: std::io::Error::other("the TraCI reader thread stopped"),
                }))
            }),
            Source::Closed => Err(Stop::Ended("the TraCI connection is closed".into())),
        };
        match tick {
            Ok(agents) => {
                self.agents = agents;
                self.steps += 1;
                Ok(&self.agents)
            }
            Err(Stop::Ended(reason)) => Err(TrafficError::Ended {
                at_s: self.steps as f64 * self.step_s,
                reason,
            }),
            Err(Stop::Failed(e)) => Err(e.into()),
        }
    }

    fn describe(&self) -> String {
        format!("sumo-traci {}", self.version.trim_start_matches("SUMO "))
    }

    /// Close SUMO (it flushes its outputs), reap it, and say how many warnings it wrote and
    /// where its log is.
    fn finish(&mut self) -> Vec<String> {
        self.close();
        let start = Instant::now();
        while start.elapsed() < CLOSE_GRACE && self.child.try_wait().is_none() {
            std::thread::sleep(Duration::from_millis(5));
        }
        self.child.kill_and_reap();
        self.stderr.wait_closed();
        let n = self.stderr.warnings();
        let count = match n {
            0 => "no warnings".to_string(),
            1 => "1 warning".to_string(),
            n => format!("{n} warnings"),
        };
        vec![match &self.stderr.log {
            Some(log) => format!("SUMO wrote {count} ({})", log.display()),
            None => format!("SUMO wrote {count}"),
        }]
    }
}

/// How long SUMO may take to finish its outputs after `close` before it is killed.
const CLOSE_GRACE: Duration = Duration::from_secs(1);

impl Drop for TraciTraffic {
    /// Ask SUMO to close and give it `CLOSE_GRACE`; `leftovers` then kills and reaps it and
    /// removes the generated trips.
    fn drop(&mut self) {
        self.close();
    }
}

/// Write random trips for `net` into the work directory, or a fresh temporary one registered
/// in `leftovers`.
fn write_trips(
    opts: &SumoOptions,
    net: &NetInfo,
    leftovers: &Leftovers,
) -> Result<PathBuf, SumoError> {
    let dir = match &opts.work_dir {
        Some(d) => {
            std::fs::create_dir_all(d).map_err(|source| SumoError::Write {
                path: d.clone(),
                source,
            })?;
            d.clone()
        }
        None => {
            let d =
                std::env::temp_dir().join(format!("civs-sumo-{}-{}", std::process::id(), unique()));
            leftovers
                .create_temp_dir(&d)
                .map_err(|source| SumoError::Write {
                    path: d.clone(),
                    source,
                })?;
            d
        }
    };
    let file = dir.join("civs-trips.rou.xml");
    write_random_trips(net, &opts.trips, opts.seed, &file)?;
    Ok(file)
}

fn unique() -> u64 {
    use std::sync::atomic::AtomicU64;
    static NEXT: AtomicU64 = AtomicU64::new(0);
    NEXT.fetch_add(1, Ordering::Relaxed)
}

//! One robot's link to the others over Zenoh, on the loopback only: robot
//! i listens on `tcp/127.0.0.1:(port_base + i)` and connects to every other
//! robot's endpoint; multicast and gossip scouting are off, so nothing is
//! sent to any other address. Keys: `eusbsp/<run>/stack/<id>` (messages)
//! and `eusbsp/<run>/alive/<id>` (liveliness tokens, the start barrier).
//!
//! Lock step: after step k a robot publishes its stack and then waits for
//! the step-k stacks of the robots in range. Delivery is reliable (TCP,
//! reliable QoS, blocking congestion control: a full queue waits, it never
//! drops). Liveliness tells a robot that left (its session closed: dead or
//! done) from one that is slow: one that left is out of range at once; a
//! live one that sends nothing within the timeout is out of range too, and
//! either is reported ([`Silence`]) so that a run can fail on it. A message
//! that fails its checks ([`super::decode`]: size, tag, shape, run) or is a
//! replay (a step at or before the sender's last) is dropped and counted,
//! never a crash.

use super::auth::MessageKey;
use super::message::{decode, encode, Envelope, MESSAGE_VERSION};
use crate::beliefs::distributed::Stack;
use crate::{Error, Result};
use std::collections::{BTreeMap, BTreeSet};
use std::sync::mpsc::{Receiver, RecvTimeoutError};
use std::time::{Duration, Instant};
use zenoh::pubsub::{Publisher, Subscriber};
use zenoh::sample::{Sample, SampleKind};
use zenoh::{Config, Session, Wait};

/// The `[multirobot.zenoh]` table (and `eusbsp robot`'s flags).
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ZenohOptions {
    /// Robot i listens on port_base + i.
    pub port_base: u16,
    /// Seconds a robot waits for a stack before it treats the sender as
    /// out of range.
    pub timeout_s: f64,
    /// Seconds a robot waits at the start for the others to be up (their
    /// liveliness tokens); one still missing is out of range from the start.
    pub start_timeout_s: f64,
    /// Larger messages are refused.
    pub max_message_bytes: usize,
}

impl Default for ZenohOptions {
    fn default() -> Self {
        Self {
            port_base: 17447,
            timeout_s: 30.0,
            start_timeout_s: 60.0,
            max_message_bytes: 256 << 20,
        }
    }
}

impl ZenohOptions {
    /// Checks the options; `field` names them in errors.
    pub fn validate(&self, field: &str, robots: &[u32]) -> Result<()> {
        for (name, t) in [
            ("timeout_s", self.timeout_s),
            ("start_timeout_s", self.start_timeout_s),
        ] {
            // Below a millisecond no stack can arrive: a typo (1e-300).
            if !(0.001..=3600.0).contains(&t) {
                return Err(Error::invalid(
                    format!("{field}.{name}"),
                    format!("expected 0.001 to 3600 seconds, got {t}"),
                ));
            }
        }
        let top = robots.iter().max().copied().unwrap_or(0);
        if self.port_base < 1024 || u32::from(self.port_base) + top > 65535 {
            return Err(Error::invalid(
                format!("{field}.port_base"),
                format!("expected a port from 1024 with port_base + {top} ≤ 65535"),
            ));
        }
        if self.max_message_bytes < 1024 {
            return Err(Error::invalid(
                format!("{field}.max_message_bytes"),
                "expected at least 1024 bytes",
            ));
        }
        Ok(())
    }

    fn endpoint(&self, robot: u32) -> String {
        format!("tcp/127.0.0.1:{}", u32::from(self.port_base) + robot)
    }
}

/// Why a robot is out of range.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Silence {
    /// Not up within the start timeout.
    NeverCame,
    /// Its session closed (the process ended) before its stack came.
    Left,
    /// Alive, but no stack within the timeout.
    Quiet,
}

impl Silence {
    /// What happened, for a warning or an error.
    pub fn describe(self) -> &'static str {
        match self {
            Silence::NeverCame => "never came up",
            Silence::Left => "left (its session closed) before sending its stack",
            Silence::Quiet => "is alive but sent no stack within the timeout",
        }
    }
}

/// What a wait for stacks gave.
#[derive(Debug, Default)]
pub struct Collected {
    /// (sender, stack) of every robot waited for that sent in time.
    pub stacks: Vec<(u32, Stack)>,
    /// Robots that fell silent now, and why.
    pub silenced: Vec<(u32, Silence)>,
}

/// What the link's subscribers hand the robot, in arrival order.
enum Event {
    Stack(Sample),
    Up(u32),
    Gone(u32),
}

/// How long a robot whose session closed may still deliver what it sent
/// before (its last stack and the close travel the same link, so this is
/// only a margin).
const GRACE: Duration = Duration::from_millis(250);

/// One robot's Zenoh session, lock-stepped.
pub struct ZenohLink {
    id: u32,
    run: String,
    key: MessageKey,
    options: ZenohOptions,
    session: Session,
    publisher: Publisher<'static>,
    _stacks: Subscriber<()>,
    _liveliness: Subscriber<()>,
    events: Receiver<Event>,
    _token: zenoh::liveliness::LivelinessToken,
    inbox: BTreeMap<(u32, u32), Stack>,
    /// The last step heard from each robot: a message at or before it is a replay.
    heard: BTreeMap<u32, u32>,
    up: BTreeSet<u32>,
    /// Robots whose session closed, and when this robot saw it.
    gone: BTreeMap<u32, Instant>,
    silent: BTreeSet<u32>,
    /// Why each dropped message was refused.
    pub rejected: Vec<String>,
}

fn zenoh_error(what: &str) -> impl Fn(zenoh::Error) -> Error + '_ {
    move |e| Error::invalid("zenoh", format!("{what}: {e}"))
}

/// The robot id at the end of a key (`…/<id>`).
fn key_robot(key: &str) -> Option<u32> {
    key.rsplit('/').next().and_then(|s| s.parse::<u32>().ok())
}

impl ZenohLink {
    /// Opens robot `id`'s session among `robots` for run `run` (a key
    /// chunk: letters, digits, '-', '_'), its messages signed and checked
    /// with `key`, and waits, up to the start timeout, for the others to be
    /// up; those that are not are silent from the start.
    pub fn open(
        run: &str,
        id: u32,
        robots: &[u32],
        options: ZenohOptions,
        key: MessageKey,
    ) -> Result<Self> {
        options.validate("zenoh", robots)?;
        if run.is_empty()
            || !run
                .chars()
                .all(|c| c.is_ascii_alphanumeric() || c == '-' || c == '_')
        {
            return Err(Error::invalid(
                "run",
                "expected letters, digits, '-' or '_' (a Zenoh key chunk)",
            ));
        }
        let mut config = Config::default();
        let others: Vec<String> = robots
            .iter()
            .filter(|r| **r != id)
            .map(|r| format!("\"{}\"", options.endpoint(*r)))
            .collect();
        for (key, value) in [
            ("mode", "\"peer\"".to_string()),
            (
                "listen/endpoints",
                format!("[\"{}\"]", options.endpoint(id)),
            ),
            ("connect/endpoints", format!("[{}]", others.join(","))),
            ("scouting/multicast/enabled", "false".into()),
            ("scouting/gossip/enabled", "false".into()),
        ] {
            config
                .insert_json5(key, &value)
                .map_err(|e| Error::invalid("zenoh config", format!("{key}: {e}")))?;
        }
        let session = zenoh::open(config).wait().map_err(zenoh_error("open"))?;
        let (sender, events) = std::sync::mpsc::channel();
        let to_inbox = sender.clone();
        let stacks = session
            .declare_subscriber(format!("eusbsp/{run}/stack/*"))
            .callback(move |sample| {
                // The receiver gone means the link is closing: nothing to do.
                let _ = to_inbox.send(Event::Stack(sample));
            })
            .wait()
            .map_err(zenoh_error("subscribe"))?;
        let liveliness = session
            .liveliness()
            .declare_subscriber(format!("eusbsp/{run}/alive/*"))
            .history(true)
            .callback(move |sample| {
                if let Some(r) = key_robot(sample.key_expr().as_str()) {
                    let _ = sender.send(match sample.kind() {
                        SampleKind::Put => Event::Up(r),
                        SampleKind::Delete => Event::Gone(r),
                    });
                }
            })
            .wait()
            .map_err(zenoh_error("liveliness subscriber"))?;
        let token = session
            .liveliness()
            .declare_token(format!("eusbsp/{run}/alive/{id}"))
            .wait()
            .map_err(zenoh_error("liveliness token"))?;
        let publisher = session
            .declare_publisher(format!("eusbsp/{run}/stack/{id}"))
            // Zenoh's default drops a message when the queue is full: a stack
            // (about 1 MB late in a run) lost that way made a live robot look
            // silent. Blocking waits for room instead.
            .congestion_control(zenoh::qos::CongestionControl::Block)
            .wait()
            .map_err(zenoh_error("publisher"))?;
        let mut link = Self {
            id,
            run: run.to_string(),
            key,
            options,
            session,
            publisher,
            _stacks: stacks,
            _liveliness: liveliness,
            events,
            _token: token,
            inbox: BTreeMap::new(),
            heard: BTreeMap::new(),
            up: BTreeSet::new(),
            gone: BTreeMap::new(),
            silent: BTreeSet::new(),
            rejected: Vec::new(),
        };
        link.barrier(robots)?;
        Ok(link)
    }

    /// Waits until every other robot's liveliness token is seen.
    fn barrier(&mut self, robots: &[u32]) -> Result<()> {
        let deadline = Instant::now() + Duration::from_secs_f64(self.options.start_timeout_s);
        let others: Vec<u32> = robots.iter().copied().filter(|r| *r != self.id).collect();
        while !others.iter().all(|r| self.up.contains(r)) {
            let now = Instant::now();
            if now >= deadline || !self.next_event(deadline - now)? {
                break;
            }
        }
        self.silent
            .extend(others.into_iter().filter(|r| !self.up.contains(r)));
        Ok(())
    }

    /// Handles the next event, waiting up to `wait`; false when none came.
    fn next_event(&mut self, wait: Duration) -> Result<bool> {
        match self.events.recv_timeout(wait) {
            Ok(Event::Stack(sample)) => self.accept(&sample),
            Ok(Event::Up(r)) => {
                self.up.insert(r);
            }
            Ok(Event::Gone(r)) => {
                self.gone.entry(r).or_insert_with(Instant::now);
            }
            Err(RecvTimeoutError::Timeout) => return Ok(false),
            Err(RecvTimeoutError::Disconnected) => {
                return Err(Error::invalid("zenoh", "the session's subscribers closed"));
            }
        }
        Ok(true)
    }

    /// Robots treated as out of range for good.
    pub fn silent(&self) -> &BTreeSet<u32> {
        &self.silent
    }

    /// Sends this robot's stack after `step`; returns the message's size.
    pub fn publish(&mut self, step: u32, stack: &Stack) -> Result<usize> {
        let bytes = encode(
            &Envelope {
                version: MESSAGE_VERSION,
                run: self.run.clone(),
                sender: self.id,
                step,
                stack: stack.clone(),
            },
            &self.key,
        )?;
        let size = bytes.len();
        self.publisher
            .put(bytes)
            .wait()
            .map_err(zenoh_error("publish"))?;
        Ok(size)
    }

    /// Publishes raw bytes on this robot's key (tests send corrupt messages).
    pub fn publish_raw(&mut self, bytes: Vec<u8>) -> Result<()> {
        self.publisher
            .put(bytes)
            .wait()
            .map_err(zenoh_error("publish"))
    }

    /// Waits for the step-`step` stacks of `from` (those not silent): until
    /// each came, or its robot left, or the timeout; those that did not
    /// come are silent from then on.
    pub fn collect(&mut self, step: u32, from: &[u32]) -> Result<Collected> {
        let deadline = Instant::now() + Duration::from_secs_f64(self.options.timeout_s);
        let wanted: Vec<u32> = from
            .iter()
            .copied()
            .filter(|r| *r != self.id && !self.silent.contains(r))
            .collect();
        loop {
            let now = Instant::now();
            let waiting: Vec<u32> = wanted
                .iter()
                .copied()
                .filter(|r| !self.inbox.contains_key(&(step, *r)))
                .filter(|r| self.gone.get(r).is_none_or(|t| now < *t + GRACE))
                .collect();
            if waiting.is_empty() || now >= deadline {
                break;
            }
            // Wake when the grace of a robot that left ends, at the latest.
            let until = waiting
                .iter()
                .filter_map(|r| self.gone.get(r).map(|t| *t + GRACE))
                .fold(deadline, Instant::min);
            self.next_event(until.saturating_duration_since(now))?;
        }
        let mut out = Collected::default();
        for r in wanted {
            match self.inbox.remove(&(step, r)) {
                Some(stack) => out.stacks.push((r, stack)),
                None => {
                    self.silent.insert(r);
                    let why = if self.gone.contains_key(&r) {
                        Silence::Left
                    } else {
                        Silence::Quiet
                    };
                    out.silenced.push((r, why));
                }
            }
        }
        // Older messages are of no use any more.
        self.inbox.retain(|(s, _), _| *s > step);
        Ok(out)
    }

    fn accept(&mut self, sample: &Sample) {
        let bytes = sample.payload().to_bytes();
        let key = sample.key_expr().as_str();
        let key_sender = key_robot(key);
        match decode(&bytes, self.options.max_message_bytes, &self.run, &self.key) {
            Ok(e) if key_sender != Some(e.sender) => self.rejected.push(format!(
                "a message on {key} claims to be from robot {}",
                e.sender
            )),
            // A robot's own messages come back to its own subscriber.
            Ok(e) if e.sender == self.id => {}
            Ok(e) => {
                // A robot sends each step once, in order, over one link: a
                // step at or before the last one heard is a replay.
                if let Some(last) = self.heard.get(&e.sender).filter(|l| e.step <= **l) {
                    self.rejected.push(format!(
                        "a message on {key} for step {} after step {last}: a replay",
                        e.step
                    ));
                    return;
                }
                self.heard.insert(e.sender, e.step);
                self.inbox.insert((e.step, e.sender), e.stack);
            }
            Err(e) => self.rejected.push(format!("message on {key} refused: {e}")),
        }
    }

    /// Lets the last messages leave, then closes the session.
    pub fn close(self) -> Result<()> {
        std::thread::sleep(Duration::from_millis(300));
        self.session.close().wait().map_err(zenoh_error("close"))
    }
}

//! Layer beside the beliefs: how robots' stacks travel between processes.
//! [`message`]: the versioned envelope and its checks (JSON, so f64 round
//! trips exactly and a multi-process run equals the in-process one);
//! [`auth`]: the key that signs a run's messages;
//! [`zenoh`]: one robot's link over Zenoh on 127.0.0.1, lock-stepped.
//! May use `math`, `graph`, `models`, `io` and `beliefs`.

pub mod auth;
pub mod message;
pub mod zenoh;

pub use auth::{MessageKey, KEY_VARIABLE};
pub use message::{decode, encode, Envelope, MESSAGE_VERSION};
pub use zenoh::{Collected, Silence, ZenohLink, ZenohOptions};

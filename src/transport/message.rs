//! The message robots exchange: one robot's stack after a step, in an
//! envelope with the format version, the run it belongs to, the sender and
//! the step. Encoded as JSON (serde_json with exact f64 round trips): a
//! received stack is bit for bit the one sent. Decoding refuses, with one
//! error saying why, a message over the size limit, one that is not valid
//! JSON of this shape (corrupt or truncated), one of another version and
//! one whose information factors do not check out.

use crate::beliefs::distributed::Stack;
use crate::{Error, Result};

/// The envelope format; bump it when the shape changes.
pub const MESSAGE_VERSION: u32 = 1;

/// One message.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Envelope {
    pub version: u32,
    /// Which run (study and seed) the message belongs to.
    pub run: String,
    pub sender: u32,
    /// The step after which the stack was sent.
    pub step: u32,
    pub stack: Stack,
}

/// The bytes of an envelope.
pub fn encode(envelope: &Envelope) -> Result<Vec<u8>> {
    serde_json::to_vec(envelope).map_err(|e| Error::invalid("message", e.to_string()))
}

/// An envelope from bytes, checked: size, shape, version, run.
pub fn decode(bytes: &[u8], max_bytes: usize, run: &str) -> Result<Envelope> {
    if bytes.len() > max_bytes {
        return Err(Error::invalid(
            "message",
            format!(
                "{} bytes, more than the limit of {max_bytes}",
                bytes.len()
            ),
        ));
    }
    // The version first, so that a message of another format says so.
    #[derive(serde::Deserialize)]
    struct Version {
        version: u32,
    }
    let version: Version = serde_json::from_slice(bytes)
        .map_err(|e| Error::invalid("message", format!("not a message envelope: {e}")))?;
    if version.version != MESSAGE_VERSION {
        return Err(Error::invalid(
            "message",
            format!(
                "format version {}, expected {MESSAGE_VERSION}",
                version.version
            ),
        ));
    }
    let envelope: Envelope = serde_json::from_slice(bytes)
        .map_err(|e| Error::invalid("message", format!("not a valid message: {e}")))?;
    if envelope.run != run {
        return Err(Error::invalid(
            "message",
            format!("from run {:?}, expected {run:?}", envelope.run),
        ));
    }
    Ok(envelope)
}

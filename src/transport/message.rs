//! The message robots exchange: one robot's stack after a step, in an
//! envelope with the format version, the run it belongs to, the sender and
//! the step. Encoded as JSON (serde_json with exact f64 round trips): a
//! received stack is bit for bit the one sent. On the wire the JSON follows
//! its tag under the run's key ([`super::auth`]). Decoding refuses, with one
//! error saying why, a message over the size limit, one whose tag does not
//! check out (forged, altered, of another run), one that is not valid JSON
//! of this shape, one of another version and one whose information factors
//! do not check out.

use super::auth::MessageKey;
use crate::beliefs::distributed::Stack;
use crate::error::one_line;
use crate::{Error, Result};

/// The envelope format; bump it when the shape changes (2: signed).
pub const MESSAGE_VERSION: u32 = 2;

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

/// The bytes of an envelope, signed with `key`.
pub fn encode(envelope: &Envelope, key: &MessageKey) -> Result<Vec<u8>> {
    let body =
        serde_json::to_vec(envelope).map_err(|e| Error::invalid("message", e.to_string()))?;
    Ok(key.sign(&body))
}

/// An envelope from bytes, checked: size, tag, shape, version, run.
pub fn decode(bytes: &[u8], max_bytes: usize, run: &str, key: &MessageKey) -> Result<Envelope> {
    if bytes.len() > max_bytes {
        return Err(Error::invalid(
            "message",
            format!("{} bytes, more than the limit of {max_bytes}", bytes.len()),
        ));
    }
    let bytes = key
        .verify(bytes)
        .map_err(|why| Error::invalid("message", why))?;
    // The version first, so that a message of another format says so.
    #[derive(serde::Deserialize)]
    struct Version {
        version: u32,
    }
    let version: Version = serde_json::from_slice(bytes).map_err(|e| {
        Error::invalid("message", one_line(&format!("not a message envelope: {e}")))
    })?;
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
        .map_err(|e| Error::invalid("message", one_line(&format!("not a valid message: {e}"))))?;
    if envelope.run != run {
        return Err(Error::invalid(
            "message",
            format!("from run {:?}, expected {run:?}", envelope.run),
        ));
    }
    Ok(envelope)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::beliefs::distributed::{PoseInformation, Slot, SlotRealization};
    use crate::graph::Key;
    use crate::math::geometry::Pose2;
    use crate::transport::auth::TAG_BYTES;
    use crate::TestResult;

    fn key() -> MessageKey {
        MessageKey::derived(b"study", 1)
    }

    fn envelope() -> Result<Envelope> {
        let mut xi = PoseInformation::new();
        xi.add_block(Key::Object(4), Pose2::new(1.0, 2.0, 0.1 + 0.2))?;
        xi.add_prior(
            Key::Object(4),
            &Pose2::new(0.3, -1.0 / 3.0, 2.0),
            &nalgebra::DMatrix::from_diagonal(&nalgebra::DVector::from_vec(vec![0.7, 1.1, 0.3])),
        )?;
        let mut stack = Stack::new();
        stack.set(Slot {
            robot: 2,
            stamp: 5,
            objects: vec![4],
            realizations: vec![SlotRealization {
                classes: vec![1],
                ln_phi: -std::f64::consts::LN_2,
                xi,
            }],
        });
        Ok(Envelope {
            version: MESSAGE_VERSION,
            run: "study-1".into(),
            sender: 2,
            step: 5,
            stack,
        })
    }

    /// A stack survives the wire bit for bit.
    #[test]
    fn envelopes_round_trip_exactly() -> TestResult {
        let e = envelope()?;
        let back = decode(&encode(&e, &key())?, 1 << 20, "study-1", &key())?;
        assert_eq!(back, e);
        Ok(())
    }

    /// Every bad message is one error naming what is wrong.
    #[test]
    fn bad_messages_are_refused_with_a_reason() -> TestResult {
        let key = key();
        let signed = encode(&envelope()?, &key)?;
        let text = String::from_utf8(signed[TAG_BYTES..].to_vec())?;
        // Well signed but wrong inside (what only a holder of the key could send).
        let sign = |text: String| key.sign(text.as_bytes());
        let mut flipped = signed.clone();
        let last = flipped.len() - 2;
        flipped[last] ^= 1;
        let cases: Vec<(Vec<u8>, usize, &str, &str)> = vec![
            (signed.clone(), 10, "study-1", "more than the limit"),
            (flipped, 1 << 20, "study-1", "does not check out"),
            (
                MessageKey::derived(b"other study", 1).sign(text.as_bytes()),
                1 << 20,
                "study-1",
                "does not check out",
            ),
            (
                text.clone().into_bytes(),
                1 << 20,
                "study-1",
                "does not check out",
            ),
            (
                b"short".to_vec(),
                1 << 20,
                "study-1",
                "shorter than its tag",
            ),
            (
                sign(text[..text.len() / 2].to_string()),
                1 << 20,
                "study-1",
                "not a message envelope",
            ),
            (
                key.sign(b"\xff\x00garbage"),
                1 << 20,
                "study-1",
                "not a message envelope",
            ),
            (
                sign(text.replace("\"version\":2", "\"version\":3")),
                1 << 20,
                "study-1",
                "format version 3",
            ),
            (signed.clone(), 1 << 20, "study-2", "from run"),
            (
                sign(text.replace("\"stamp\":5", "\"stamp\":-5")),
                1 << 20,
                "study-1",
                "not a valid message",
            ),
            (
                sign(text.replacen("\"info_upper\":[", "\"info_upper\":[1.0,", 1)),
                1 << 20,
                "study-1",
                "upper-triangle",
            ),
        ];
        for (bytes, max, run, expected) in cases {
            let err = decode(&bytes, max, run, &key)
                .err()
                .ok_or("accepted")?
                .to_string();
            assert!(err.contains(expected), "{expected:?} not in {err:?}");
        }
        Ok(())
    }
}

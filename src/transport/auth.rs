//! The key that authenticates one run's messages (docs/design.md#multi-robot):
//! every message carries an HMAC-SHA-256 tag over its bytes, so a message
//! from outside the run (a forged or altered stack, a robot of another run)
//! is refused. The parent of a run draws a fresh key from the operating
//! system and hands it to its robots in [`KEY_VARIABLE`] (the environment,
//! not the command line: other users cannot read it from the process list).
//! A robot started by hand without it derives the key from the study file
//! and the seed: that refuses robots of another world, not a forger who has
//! the study file, and the robot says so.

use crate::{Error, Result};
use hmac::digest::KeyInit;
use hmac::{Hmac, Mac};
use sha2::{Digest, Sha256};

/// The environment variable a run's robots get their key from (64 hex digits).
pub const KEY_VARIABLE: &str = "EUSBSP_ROBOT_KEY";

/// Bytes of a message's tag.
pub const TAG_BYTES: usize = 32;

/// A run's message key.
#[derive(Clone, PartialEq, Eq)]
pub struct MessageKey([u8; 32]);

impl std::fmt::Debug for MessageKey {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        // Never the key itself in a log or an error.
        f.write_str("MessageKey(..)")
    }
}

impl MessageKey {
    /// A fresh key from the operating system's random source.
    pub fn random() -> Result<Self> {
        use std::io::Read;
        let source = std::path::Path::new("/dev/urandom");
        let mut key = [0u8; 32];
        std::fs::File::open(source)
            .and_then(|mut f| f.read_exact(&mut key))
            .map_err(|e| Error::io(source, e))?;
        Ok(Self(key))
    }

    /// The key of a robot started without one: from the study file (its
    /// [`file_digest`]) and the seed.
    pub fn derived(study: &[u8], seed: u64) -> Self {
        let mut h = Sha256::new();
        h.update(b"eusbsp robot key 1\0");
        h.update(seed.to_le_bytes());
        h.update(study);
        Self(h.finalize().into())
    }

    /// The key in [`KEY_VARIABLE`]'s form.
    pub fn to_hex(&self) -> String {
        self.0.iter().map(|b| format!("{b:02x}")).collect()
    }

    /// A key from [`KEY_VARIABLE`]'s form.
    pub fn from_hex(text: &str) -> Result<Self> {
        let text = text.trim();
        let bad = || Error::invalid(KEY_VARIABLE, "expected 64 hexadecimal digits");
        if text.len() != 64 || !text.is_ascii() {
            return Err(bad());
        }
        let mut key = [0u8; 32];
        for (i, b) in key.iter_mut().enumerate() {
            *b = u8::from_str_radix(&text[2 * i..2 * i + 2], 16).map_err(|_| bad())?;
        }
        Ok(Self(key))
    }

    /// The key in [`KEY_VARIABLE`], if it is set.
    pub fn from_environment() -> Result<Option<Self>> {
        match std::env::var(KEY_VARIABLE) {
            Ok(text) => Self::from_hex(&text).map(Some),
            Err(std::env::VarError::NotPresent) => Ok(None),
            Err(std::env::VarError::NotUnicode(_)) => Err(Error::invalid(
                KEY_VARIABLE,
                "expected 64 hexadecimal digits",
            )),
        }
    }

    fn mac(&self) -> Hmac<Sha256> {
        hmac_of_block(&self.0)
    }

    /// `body` with its tag in front.
    pub fn sign(&self, body: &[u8]) -> Vec<u8> {
        let mut mac = self.mac();
        mac.update(body);
        let mut out = mac.finalize().into_bytes().to_vec();
        out.extend_from_slice(body);
        out
    }

    /// The body of a signed message whose tag checks out (compared in
    /// constant time), or why not.
    pub fn verify<'a>(&self, message: &'a [u8]) -> std::result::Result<&'a [u8], &'static str> {
        if message.len() < TAG_BYTES {
            return Err("shorter than its tag");
        }
        let (tag, body) = message.split_at(TAG_BYTES);
        let mut mac = self.mac();
        mac.update(body);
        mac.verify_slice(tag)
            .map(|()| body)
            .map_err(|_| "its tag does not check out (not from this run, or altered)")
    }
}

/// HMAC-SHA-256 under `key` (at most SHA-256's 64-byte block; a run's key
/// is 32 bytes). RFC 2104 zero-pads a shorter key to the block, so the
/// padded block is the same HMAC key, and it takes the constructor that
/// cannot fail.
fn hmac_of_block(key: &[u8]) -> Hmac<Sha256> {
    let mut block = [0u8; 64];
    let n = key.len().min(64);
    block[..n].copy_from_slice(&key[..n]);
    <Hmac<Sha256> as KeyInit>::new(&block.into())
}

/// SHA-256 of a study file's bytes: part of a run's Zenoh key (robots of
/// two different files never exchange messages) and of a derived key.
pub fn file_digest(bytes: &[u8]) -> [u8; 32] {
    Sha256::digest(bytes).into()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::TestResult;

    /// RFC 4231, test case 2: HMAC-SHA-256 of "what do ya want for nothing?"
    /// under the key "Jefe" (an independent value for the tag), through the
    /// zero-padded key block the messages' tags use.
    #[test]
    fn the_tag_is_rfc_4231_hmac_sha256() {
        let tag = hmac_of_block(b"Jefe")
            .chain_update(b"what do ya want for nothing?")
            .finalize()
            .into_bytes();
        let hex: String = tag.iter().map(|b| format!("{b:02x}")).collect();
        assert_eq!(
            hex,
            "5bdcc146bf60754e6a042426089575c75a003f089d2739839dec58b964ec3843"
        );
    }

    #[test]
    fn a_signed_message_verifies_and_any_change_is_refused() -> TestResult {
        let key = MessageKey::random()?;
        let signed = key.sign(b"stack after step 3");
        assert_eq!(key.verify(&signed)?, b"stack after step 3");
        for i in [0, TAG_BYTES - 1, TAG_BYTES, signed.len() - 1] {
            let mut flipped = signed.clone();
            flipped[i] ^= 1;
            assert!(
                key.verify(&flipped).is_err(),
                "byte {i} flipped was accepted"
            );
        }
        assert!(key.verify(&signed[..10]).is_err());
        let other = MessageKey::random()?;
        assert!(
            other.verify(&signed).is_err(),
            "another run's key accepted it"
        );
        Ok(())
    }

    #[test]
    fn keys_round_trip_through_hex_and_derive_per_study_and_seed() -> TestResult {
        let key = MessageKey::random()?;
        assert_eq!(MessageKey::from_hex(&key.to_hex())?, key);
        for bad in ["", "zz", &"g".repeat(64), &"0".repeat(63), &"é".repeat(32)] {
            assert!(MessageKey::from_hex(bad).is_err(), "{bad:?} accepted");
        }
        let a = MessageKey::derived(b"name = \"x\"", 1);
        assert_eq!(a, MessageKey::derived(b"name = \"x\"", 1));
        assert_ne!(a, MessageKey::derived(b"name = \"x\"", 2));
        assert_ne!(a, MessageKey::derived(b"name = \"y\"", 1));
        assert!(!format!("{key:?}").contains(&key.to_hex()[..8]));
        Ok(())
    }
}

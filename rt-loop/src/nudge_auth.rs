//! Nudge authenticity: an optional shared key between the nudge device and rt-loop. With a key,
//! each datagram is the 84-byte packet followed by its HMAC-SHA256 tag ([`TAG_LEN`] bytes,
//! [`AUTH_PACKET_LEN`] in all), and the intake takes a packet only if the tag verifies and its
//! sender stamp is later than every stamp taken before (the replay window: a recorded packet
//! sent again, even after a pause that lets the sequence restart, is refused).
//!
//! | offset | size | field |
//! |---|---|---|
//! | 0 | 84 | the nudge packet ([`crate::nudge_packet`]) |
//! | 84 | 32 | HMAC-SHA256 over bytes 0..84 under the shared key |
//!
//! The key is 32 random bytes, kept as 64 hexadecimal digits in a file only its owner can read
//! ([`NudgeKey::from_file`]). Verification copies the keyed state (no heap) and compares in
//! constant time.

use crate::nudge_packet::PACKET_LEN;
use hmac::{Hmac, Mac};
use sha2::Sha256;
use shm_types::secret_file::{SecretFileError, read_owner_only};
use std::path::Path;

/// Length of the tag after the packet, bytes.
pub const TAG_LEN: usize = 32;
/// Length of an authenticated datagram, bytes.
pub const AUTH_PACKET_LEN: usize = PACKET_LEN + TAG_LEN;
/// Length of the key, bytes.
pub const KEY_LEN: usize = 32;

/// A shared nudge key, prepared for signing and verifying.
#[derive(Clone)]
pub struct NudgeKey {
    keyed: Hmac<Sha256>,
}

impl std::fmt::Debug for NudgeKey {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str("NudgeKey(..)")
    }
}

/// Why a key file cannot be used.
#[derive(Debug, thiserror::Error)]
pub enum KeyError {
    /// The file could not be read, or others than its owner may read it.
    #[error(transparent)]
    File(#[from] SecretFileError),
    /// The file does not hold 64 hexadecimal digits.
    #[error("{path}: a nudge key is {KEY_LEN} bytes as 64 hexadecimal digits")]
    Format {
        /// The key file.
        path: String,
    },
}

impl NudgeKey {
    /// A key from its bytes.
    pub fn new(key: &[u8; KEY_LEN]) -> Self {
        Self {
            keyed: Hmac::<Sha256>::new_from_slice(key).expect("HMAC takes keys of any length"),
        }
    }

    /// Reads a key file: 64 hexadecimal digits (surrounding whitespace allowed), readable by
    /// its owner only.
    pub fn from_file(path: &Path) -> Result<Self, KeyError> {
        let bytes = read_owner_only(path)?;
        let key = std::str::from_utf8(&bytes)
            .ok()
            .and_then(|t| decode_key(t.trim()))
            .ok_or_else(|| KeyError::Format {
                path: path.display().to_string(),
            })?;
        Ok(Self::new(&key))
    }

    /// The tag of `packet`.
    pub fn tag(&self, packet: &[u8; PACKET_LEN]) -> [u8; TAG_LEN] {
        let mut mac = self.keyed.clone();
        mac.update(packet);
        mac.finalize().into_bytes().into()
    }

    /// `packet` followed by its tag, as the device sends it.
    pub fn sign(&self, packet: &[u8; PACKET_LEN]) -> [u8; AUTH_PACKET_LEN] {
        let mut out = [0u8; AUTH_PACKET_LEN];
        out[..PACKET_LEN].copy_from_slice(packet);
        out[PACKET_LEN..].copy_from_slice(&self.tag(packet));
        out
    }

    /// The packet part of an authenticated datagram whose tag verifies; `None` for a datagram
    /// of another length or a wrong tag.
    pub fn verify<'a>(&self, datagram: &'a [u8]) -> Option<&'a [u8]> {
        if datagram.len() != AUTH_PACKET_LEN {
            return None;
        }
        let (packet, tag) = datagram.split_at(PACKET_LEN);
        let mut mac = self.keyed.clone();
        mac.update(packet);
        mac.verify_slice(tag).ok().map(|()| packet)
    }
}

fn decode_key(digits: &str) -> Option<[u8; KEY_LEN]> {
    let mut key = [0u8; KEY_LEN];
    hex::decode_to_slice(digits, &mut key).ok().map(|()| key)
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::os::unix::fs::PermissionsExt;

    #[test]
    fn a_signed_packet_verifies_and_any_change_or_other_key_does_not() {
        let key = NudgeKey::new(&[7; KEY_LEN]);
        let packet = [3u8; PACKET_LEN];
        let signed = key.sign(&packet);
        assert_eq!(key.verify(&signed), Some(&packet[..]));
        let mut flipped = signed;
        flipped[10] ^= 1;
        assert_eq!(key.verify(&flipped), None);
        let mut bad_tag = signed;
        bad_tag[AUTH_PACKET_LEN - 1] ^= 0x80;
        assert_eq!(key.verify(&bad_tag), None);
        assert_eq!(NudgeKey::new(&[8; KEY_LEN]).verify(&signed), None);
        assert_eq!(key.verify(&packet), None, "an unsigned packet is refused");
    }

    #[test]
    fn key_files_must_be_private_and_well_formed() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("nudge.key");
        std::fs::write(&path, format!("{}\n", "ab".repeat(KEY_LEN))).unwrap();
        std::fs::set_permissions(&path, std::fs::Permissions::from_mode(0o644)).unwrap();
        assert!(matches!(
            NudgeKey::from_file(&path),
            Err(KeyError::File(SecretFileError::Permissions {
                mode: 0o644,
                ..
            }))
        ));
        std::fs::set_permissions(&path, std::fs::Permissions::from_mode(0o600)).unwrap();
        let key = NudgeKey::from_file(&path).unwrap();
        let packet = [1u8; PACKET_LEN];
        assert!(
            NudgeKey::new(&[0xab; KEY_LEN])
                .verify(&key.sign(&packet))
                .is_some()
        );
        std::fs::write(&path, "abc").unwrap();
        assert!(matches!(
            NudgeKey::from_file(&path),
            Err(KeyError::Format { .. })
        ));
        assert!(matches!(
            NudgeKey::from_file(&dir.path().join("missing")),
            Err(KeyError::File(SecretFileError::Read { .. }))
        ));
    }
}

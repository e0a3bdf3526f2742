//! Adapter signatures: the trainer signs an adapter package's manifest (`adapter.toml`) with
//! an ed25519 key, and inference, when it is given the matching public key, serves only
//! packages whose signature verifies. The manifest records the sha256 of every other file, so
//! the signature covers the whole package.
//!
//! The signature is the file [`SIGNATURE_FILE`] in the package: 128 hexadecimal digits (the
//! 64-byte ed25519 signature over the manifest's bytes). Keys are files of 64 hexadecimal
//! digits: the 32-byte secret seed ([`AdapterSigner::from_file`], readable by its owner only)
//! or the 32-byte public key ([`AdapterVerifier::from_file`]).

use ed25519_dalek::{Signature, Signer, SigningKey, VerifyingKey};
use shm_types::secret_file::{SecretFileError, read_owner_only};
use std::path::{Path, PathBuf};

/// The signature file inside an adapter package.
pub const SIGNATURE_FILE: &str = "adapter.toml.sig";

/// Why a key or a signature cannot be used.
#[derive(Debug, thiserror::Error)]
pub enum SignatureError {
    /// A file could not be read.
    #[error("{path}: {source}")]
    Read {
        /// The file.
        path: PathBuf,
        /// The cause.
        source: std::io::Error,
    },
    /// The secret key file could not be read, or others than its owner may read it.
    #[error(transparent)]
    SecretFile(#[from] SecretFileError),
    /// A key or signature file that does not hold the right number of hexadecimal digits, or
    /// a public key that is not a valid curve point.
    #[error("{path}: {what}")]
    Format {
        /// The file.
        path: PathBuf,
        /// What is wrong.
        what: &'static str,
    },
    /// The package has no signature file.
    #[error("{0}: unsigned (no {SIGNATURE_FILE}), and this process serves signed adapters only")]
    Unsigned(PathBuf),
    /// The signature does not verify over the manifest under the configured key.
    #[error("{0}: the signature does not match the manifest under the configured key")]
    Mismatch(PathBuf),
}

fn read(path: &Path) -> Result<Vec<u8>, SignatureError> {
    std::fs::read(path).map_err(|source| SignatureError::Read {
        path: path.to_path_buf(),
        source,
    })
}

fn hex_bytes<const N: usize>(
    path: &Path,
    text: &[u8],
    what: &'static str,
) -> Result<[u8; N], SignatureError> {
    let mut out = [0u8; N];
    std::str::from_utf8(text)
        .ok()
        .and_then(|t| hex::decode_to_slice(t.trim(), &mut out).ok())
        .map(|()| out)
        .ok_or_else(|| SignatureError::Format {
            path: path.to_path_buf(),
            what,
        })
}

/// The trainer's side: signs manifests.
pub struct AdapterSigner {
    key: SigningKey,
}

impl AdapterSigner {
    /// A signer from a 32-byte secret seed.
    pub fn new(seed: &[u8; 32]) -> Self {
        Self {
            key: SigningKey::from_bytes(seed),
        }
    }

    /// Reads a secret key file (64 hexadecimal digits, readable by its owner only).
    pub fn from_file(path: &Path) -> Result<Self, SignatureError> {
        let seed = hex_bytes::<32>(
            path,
            &read_owner_only(path)?,
            "a signing key is 64 hexadecimal digits",
        )?;
        Ok(Self::new(&seed))
    }

    /// The public key that verifies this signer's signatures, as 64 hexadecimal digits (what
    /// inference's `--adapter-public-key` file holds).
    pub fn public_key_hex(&self) -> String {
        hex::encode(self.key.verifying_key().as_bytes())
    }

    /// The signature file's name and contents for `manifest`.
    pub fn seal(&self, manifest: &[u8]) -> (String, Vec<u8>) {
        let signature = self.key.sign(manifest);
        (
            SIGNATURE_FILE.to_owned(),
            format!("{}\n", hex::encode(signature.to_bytes())).into_bytes(),
        )
    }
}

/// Inference's side: checks that a package was signed by the trainer's key.
#[derive(Clone, Debug)]
pub struct AdapterVerifier {
    key: VerifyingKey,
}

impl AdapterVerifier {
    /// Reads a public key file (64 hexadecimal digits).
    pub fn from_file(path: &Path) -> Result<Self, SignatureError> {
        let bytes = hex_bytes::<32>(path, &read(path)?, "a public key is 64 hexadecimal digits")?;
        let key = VerifyingKey::from_bytes(&bytes).map_err(|_| SignatureError::Format {
            path: path.to_path_buf(),
            what: "not an ed25519 public key",
        })?;
        Ok(Self { key })
    }

    /// A verifier for `signer`'s key (tests, tools).
    pub fn of(signer: &AdapterSigner) -> Self {
        Self {
            key: signer.key.verifying_key(),
        }
    }

    /// Checks the package in `dir`: its manifest's signature must verify under the key.
    pub fn verify_package(&self, dir: &Path, manifest_name: &str) -> Result<(), SignatureError> {
        let sig_path = dir.join(SIGNATURE_FILE);
        if !sig_path.is_file() {
            return Err(SignatureError::Unsigned(dir.to_path_buf()));
        }
        let manifest = read(&dir.join(manifest_name))?;
        let signature = Signature::from_bytes(&hex_bytes::<64>(
            &sig_path,
            &read(&sig_path)?,
            "a signature is 128 hexadecimal digits",
        )?);
        self.key
            .verify_strict(&manifest, &signature)
            .map_err(|_| SignatureError::Mismatch(dir.to_path_buf()))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_sealed_manifest_verifies_and_a_changed_one_or_another_key_does_not() {
        let dir = tempfile::tempdir().unwrap();
        let signer = AdapterSigner::new(&[9; 32]);
        let verifier = AdapterVerifier::of(&signer);
        let manifest = b"format = \"flowcorrect-adapter/1\"\n";
        std::fs::write(dir.path().join("adapter.toml"), manifest).unwrap();
        assert!(matches!(
            verifier.verify_package(dir.path(), "adapter.toml"),
            Err(SignatureError::Unsigned(_))
        ));
        let (name, bytes) = signer.seal(manifest);
        std::fs::write(dir.path().join(&name), &bytes).unwrap();
        verifier.verify_package(dir.path(), "adapter.toml").unwrap();
        let other = AdapterVerifier::of(&AdapterSigner::new(&[10; 32]));
        assert!(matches!(
            other.verify_package(dir.path(), "adapter.toml"),
            Err(SignatureError::Mismatch(_))
        ));
        std::fs::write(dir.path().join("adapter.toml"), b"format = \"other\"\n").unwrap();
        assert!(matches!(
            verifier.verify_package(dir.path(), "adapter.toml"),
            Err(SignatureError::Mismatch(_))
        ));
        std::fs::write(dir.path().join(SIGNATURE_FILE), b"zz").unwrap();
        assert!(matches!(
            verifier.verify_package(dir.path(), "adapter.toml"),
            Err(SignatureError::Format { .. })
        ));
    }

    #[test]
    fn key_files_round_trip_and_a_readable_secret_is_refused() {
        use std::os::unix::fs::PermissionsExt;
        let dir = tempfile::tempdir().unwrap();
        let secret = dir.path().join("adapter-signing.key");
        std::fs::write(&secret, "11".repeat(32)).unwrap();
        std::fs::set_permissions(&secret, std::fs::Permissions::from_mode(0o640)).unwrap();
        assert!(matches!(
            AdapterSigner::from_file(&secret),
            Err(SignatureError::SecretFile(
                SecretFileError::Permissions { .. }
            ))
        ));
        std::fs::set_permissions(&secret, std::fs::Permissions::from_mode(0o600)).unwrap();
        let signer = AdapterSigner::from_file(&secret).unwrap();
        let public = dir.path().join("adapter-signing.pub");
        std::fs::write(&public, signer.public_key_hex()).unwrap();
        let verifier = AdapterVerifier::from_file(&public).unwrap();
        std::fs::write(dir.path().join("adapter.toml"), b"x").unwrap();
        let (name, bytes) = signer.seal(b"x");
        std::fs::write(dir.path().join(name), bytes).unwrap();
        verifier.verify_package(dir.path(), "adapter.toml").unwrap();
    }
}

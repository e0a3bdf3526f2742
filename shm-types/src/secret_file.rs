//! Reading a secret (a shared nudge key, an adapter signing key): the file must be readable by
//! its owner only, as ssh insists for its keys, so that another local user cannot take it.

use std::path::{Path, PathBuf};

/// Why a secret file cannot be used.
#[derive(Debug, thiserror::Error)]
pub enum SecretFileError {
    /// The file could not be read.
    #[error("{}: {source}", path.display())]
    Read {
        /// The file.
        path: PathBuf,
        /// The cause.
        source: std::io::Error,
    },
    /// Others than its owner may read or write the file.
    #[error("{}: a key must be readable by its owner only (chmod 600), mode is {mode:o}", path.display())]
    Permissions {
        /// The file.
        path: PathBuf,
        /// Its permission bits.
        mode: u32,
    },
}

/// The contents of `path`, refused when its group or others have any permission on it.
pub fn read_owner_only(path: &Path) -> Result<Vec<u8>, SecretFileError> {
    use std::os::unix::fs::PermissionsExt;
    let read_error = |source| SecretFileError::Read {
        path: path.to_path_buf(),
        source,
    };
    let mode = std::fs::metadata(path)
        .map_err(read_error)?
        .permissions()
        .mode();
    if mode & 0o077 != 0 {
        return Err(SecretFileError::Permissions {
            path: path.to_path_buf(),
            mode: mode & 0o777,
        });
    }
    std::fs::read(path).map_err(read_error)
}

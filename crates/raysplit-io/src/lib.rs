//! Files for raysplit: image writers (PNG 8/16-bit, `.npy`), volume readers, JSON scenes.

pub mod certify;
pub mod dicom;
pub mod formats;
pub mod image;
pub mod nifti;
pub mod npy;
pub mod nrrd;
pub mod orient;
pub mod samples;
pub mod scene;
pub mod tiff;

pub use image::{save_image, to_srgb8, ImageFormat};
pub use scene::{load_volume, Scene, DEFAULT_SCENE};

/// Errors of file reading and writing; messages name the file and the field.
#[derive(Debug, thiserror::Error)]
pub enum IoError {
    /// The operating system refused (missing file, permissions, disk full).
    ///
    /// The cause is part of the message and not also a `source()`, so that printing the
    /// error with its chain (`{:#}`) names it once.
    #[error("{path}: {error}")]
    Os {
        /// The file.
        path: String,
        /// The cause.
        error: std::io::Error,
    },
    /// The file exists but its content is not what its format requires.
    #[error("{path}: {field}: {reason}")]
    Format {
        /// The file.
        path: String,
        /// The header field or part of the file.
        field: String,
        /// What is wrong.
        reason: String,
    },
    /// A format or extension raysplit does not read or write.
    #[error("{path}: {reason}")]
    Unsupported {
        /// The file.
        path: String,
        /// What is unsupported.
        reason: String,
    },
    /// The content is well-formed but the core rejects it (NaN values, bad TF, ...).
    #[error("{path}: {error}")]
    Invalid {
        /// The file.
        path: String,
        /// The core's error (in the message, not a `source()`: see [`IoError::Os`]).
        error: raysplit::Error,
    },
}

/// A JSON error in the file format's words rather than Rust's (`usize`, `f64`, a list where a
/// tagged object belongs).
pub(crate) fn json_error(e: &serde_json::Error) -> String {
    e.to_string()
        .replace("expected usize", "expected a whole number ≥ 0")
        .replace("expected u64", "expected a whole number ≥ 0")
        .replace("expected f64", "expected a number")
        .replace("expected variant identifier", r#"expected an object with a "type""#)
}

impl IoError {
    pub(crate) fn os(path: &std::path::Path, error: std::io::Error) -> Self {
        IoError::Os { path: path.display().to_string(), error }
    }
    pub(crate) fn format(path: &std::path::Path, field: &str, reason: impl Into<String>) -> Self {
        IoError::Format { path: path.display().to_string(), field: field.to_string(), reason: reason.into() }
    }

    /// An error about a header's data file (detached NRRD, raw + JSON, `.dat`, NIfTI `.hdr` +
    /// `.img`) named as `header → data: …`: the user opened the header and may not know the
    /// data file's name.
    pub(crate) fn via(self, header: &std::path::Path) -> Self {
        let prefix = |path: String| {
            let h = header.display().to_string();
            if path == h || path.starts_with(&format!("{h} → ")) {
                path
            } else {
                format!("{h} → {path}")
            }
        };
        match self {
            IoError::Os { path, error } => IoError::Os { path: prefix(path), error },
            IoError::Format { path, field, reason } => IoError::Format { path: prefix(path), field, reason },
            IoError::Unsupported { path, reason } => IoError::Unsupported { path: prefix(path), reason },
            IoError::Invalid { path, error } => IoError::Invalid { path: prefix(path), error },
        }
    }
}

/// Result with [`IoError`].
pub type Result<T> = std::result::Result<T, IoError>;

//! Errors of the core: every way a scene or a setting can be rejected.
//!
//! This module owns the error type only; it must not decide policy (which checks run where).

use std::path::Path;
use std::sync::Arc;
use thiserror::Error;

/// The system's error behind a failed read or write, kept as the [`std::error::Error::source`]
/// of [`FiatError::Io`] and [`crate::CheckpointError::Io`]. Shared, so that the errors stay
/// `Clone`; two are equal when their kind and message are.
#[derive(Clone, Debug)]
pub struct IoSource(Arc<std::io::Error>);

impl IoSource {
    /// The system's error.
    #[must_use]
    pub fn get(&self) -> &std::io::Error {
        &self.0
    }

    /// Its kind ([`std::io::ErrorKind::NotFound`], ...).
    #[must_use]
    pub fn kind(&self) -> std::io::ErrorKind {
        self.0.kind()
    }
}

impl From<std::io::Error> for IoSource {
    fn from(e: std::io::Error) -> Self {
        IoSource(Arc::new(e))
    }
}

impl std::fmt::Display for IoSource {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        self.0.fmt(f)
    }
}

impl std::error::Error for IoSource {
    fn source(&self) -> Option<&(dyn std::error::Error + 'static)> {
        self.0.source()
    }
}

impl PartialEq for IoSource {
    fn eq(&self, other: &Self) -> bool {
        self.kind() == other.kind() && self.0.to_string() == other.0.to_string()
    }
}

/// Everything that fiat-core refuses, with the place and the bound that was broken.
#[derive(Debug, Error, Clone, PartialEq)]
#[non_exhaustive]
pub enum FiatError {
    /// A `SolveOptions` field is outside its documented range.
    #[error("invalid option `{field}` = {value}: {bound}")]
    InvalidOption {
        /// Name of the field in `SolveOptions`.
        field: &'static str,
        /// The rejected value, printed.
        value: String,
        /// The bound it broke, in words.
        bound: String,
    },
    /// A material breaks the reflectance model's rules.
    #[error("material `{material}`: `{field}` {reason}")]
    InvalidMaterial {
        /// Material name.
        material: String,
        /// Field (`Kd`, `Ks`, `Ns`, `Ke`).
        field: &'static str,
        /// What was wrong.
        reason: String,
    },
    /// A triangle is unusable (non-finite vertex, zero area, unknown material).
    #[error("triangle {index}: {reason}")]
    InvalidTriangle {
        /// Index of the triangle in the scene.
        index: usize,
        /// What was wrong.
        reason: String,
    },
    /// A directional light is unusable.
    #[error("directional light {index}: {reason}")]
    InvalidLight {
        /// Index of the light in the scene.
        index: usize,
        /// What was wrong.
        reason: String,
    },
    /// The camera cannot form an image.
    #[error("camera: `{field}` {reason}")]
    InvalidCamera {
        /// Field of the camera.
        field: &'static str,
        /// What was wrong.
        reason: String,
    },
    /// A file could not be read or written.
    #[error("{path}: {message}")]
    Io {
        /// The file.
        path: String,
        /// What went wrong, the system's reason included.
        message: String,
        /// The system's error, where there was one (also [`std::error::Error::source`]).
        #[source]
        source: Option<IoSource>,
    },
    /// A scene file of a format FIAT does not read ([`crate::Scene::load`]).
    #[error("{path}: not a scene file FIAT reads (.json with its OBJ, .gltf, .glb or .obj)")]
    UnknownFormat {
        /// The file.
        path: String,
    },
    /// A scene file is malformed.
    #[error("{path}:{line}: {message}")]
    Parse {
        /// The file.
        path: String,
        /// Line number, from 1 (0 when the file as a whole is wrong).
        line: usize,
        /// What was wrong.
        message: String,
    },
    /// A glTF file is malformed or asks for what fiat cannot read ([`crate::io::gltf`]).
    #[error("{path}: {at}: {message}")]
    Gltf {
        /// The file.
        path: String,
        /// What in it: the accessor, buffer, node, mesh primitive or material, by index and name.
        at: String,
        /// What was wrong.
        message: String,
    },
    /// A scene name that is neither a built-in scene nor a scene file (`.json`, `.gltf`, `.glb`).
    #[error("unknown scene `{name}`: not a built-in scene ({}) nor a .json, .gltf or .glb scene file", known.join(", "))]
    UnknownScene {
        /// The name asked for.
        name: String,
        /// The built-in scenes' names.
        known: Vec<&'static str>,
    },
    /// A shader was used with a solver whose octree it was not built for.
    #[error("the shader was built for another octree (another scene or settings): build it from the solver that shades it")]
    ShaderMismatch,
    /// A scene was given with a solver that solved another one.
    #[error("{what}: the scene is not the one the solver solved (its triangles differ)")]
    OtherScene {
        /// What was asked.
        what: &'static str,
    },
    /// The scene has no triangles.
    #[error("the scene has no triangles")]
    EmptyScene,
    /// Nothing in the scene emits light, or no light reaches a triangle (a directional
    /// light's rays that all miss the scene).
    #[error("the scene has no light that reaches it: no material with Ke > 0 on a triangle, and no directional light with irradiance > 0 whose rays meet a triangle")]
    NoLight,
    /// The light field would not fit the memory budget.
    #[error("the light field needs about {estimate_bytes} bytes ({leaves} leaves x {directions} directions x 3 faces x {sexels}^2 sexels x 76 bytes: 24 for the field, 24 for its first flight, about 28 for the beam paths), over `memory_limit_bytes` = {limit_bytes}")]
    TooLarge {
        /// Estimated size of the light field in bytes.
        estimate_bytes: u64,
        /// The limit in `SolveOptions::memory_limit_bytes`.
        limit_bytes: u64,
        /// Leaves counted when the estimate went over.
        leaves: u64,
        /// Directions in the set.
        directions: usize,
        /// Sexels per face side.
        sexels: usize,
    },
    /// A run would allocate more than its memory limit ([`crate::limits::MemoryPlan`]).
    #[error("the run needs about {estimate_bytes} bytes, over the memory limit of {limit_bytes} bytes; the largest part is {largest}")]
    OverMemory {
        /// Estimated bytes of the whole plan.
        estimate_bytes: u64,
        /// The limit.
        limit_bytes: u64,
        /// The largest allocation, its size and the input that sizes it.
        largest: String,
    },
    /// A saved solve could not be written or read ([`crate::checkpoint`]).
    #[error(transparent)]
    Checkpoint(Box<crate::checkpoint::CheckpointError>),
    /// The system refused an allocation that the estimates allowed.
    #[error("could not allocate {bytes} bytes for {what}")]
    AllocationFailed {
        /// What was being allocated.
        what: &'static str,
        /// Its size.
        bytes: u64,
    },
}

/// Result with [`FiatError`].
pub type Result<T, E = FiatError> = std::result::Result<T, E>;

impl FiatError {
    /// [`FiatError::Io`] for `path`: the system's error `e`, its message prefixed by `what`
    /// was being done when that is not empty ("could not rename: ...").
    #[must_use]
    pub fn io(path: &Path, what: &str, e: std::io::Error) -> Self {
        let message = if what.is_empty() {
            e.to_string()
        } else {
            format!("{what}: {e}")
        };
        FiatError::Io {
            path: path.display().to_string(),
            message,
            source: Some(e.into()),
        }
    }
}

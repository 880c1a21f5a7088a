//! The facade's one error type: whatever any of fiat's crates refuses, so that a caller who
//! loads, solves in parallel and saves can use `?` throughout.
//!
//! Owns the conversions only; each crate keeps its own error and its messages.

use fiat_core::{CheckpointError, FiatError};
use fiat_parallel::ParallelError;

/// Any error of fiat: the core's (scenes, options, files, solves, checkpoints) or a parallel
/// strategy's. Its message and [`std::error::Error::source`] are those of the error it holds.
///
/// ```
/// fn render_in_parallel() -> Result<(), fiat::Error> {
///     let scene = fiat::io::scene_by_name_or_file("scene2a")?; // a core error
///     let mut strategy = fiat::parallel::DirectionOwnership::new(2)?; // a parallel one
///     let options = fiat::SolveOptions::default().with_directions(48).with_max_depth(2);
///     let mut solver = fiat::parallel::solver(&scene, options, &mut strategy)?;
///     fiat::parallel::solve(&mut solver, &mut strategy)?;
///     Ok(())
/// }
/// render_in_parallel()?;
/// let unknown = fiat::io::scene_by_name_or_file("scene9").map_err(fiat::Error::from);
/// assert!(matches!(unknown, Err(fiat::Error::Core(fiat::FiatError::UnknownScene { .. }))));
/// # Ok::<(), fiat::Error>(())
/// ```
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum Error {
    /// The core refused a scene, an option or a file, or could not allocate or save.
    #[error(transparent)]
    Core(#[from] FiatError),
    /// A parallel strategy could not start, or a worker panicked.
    #[error(transparent)]
    Parallel(#[from] ParallelError),
}

impl From<CheckpointError> for Error {
    fn from(e: CheckpointError) -> Self {
        Error::Core(e.into())
    }
}

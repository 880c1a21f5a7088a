//! Saved solves: a solver's state between balances written to one file and read back, so a
//! long solve survives a crash and a solved scene is shaded later, or elsewhere, without
//! balancing ([`Solver::checkpoint`], [`Solver::save_solution`], [`Solver::resume`]).
//!
//! Owns the on-disk format and its checks. It reads and fills the solver's state through the
//! solver's accessors; when to save is the caller's choice (`render --checkpoint-every`).
//!
//! # Format, version 1
//!
//! `FIATSAVE` (8 bytes), the format version (u32), then sections in a fixed order. A section is
//! its tag (8 ASCII bytes), the length of its payload (u64), the payload, and a CRC-32 of tag,
//! length and payload (u32, [`crc32fast`]), so every section is checked before it is used.
//! Numbers are little-endian; the beams are one contiguous block of f32 per array, read and
//! written in place ([`bytemuck`]), so a large field saves and loads at disk speed.
//!
//! | tag | payload |
//! | --- | --- |
//! | `options` | the [`SolveOptions`], 16 fields of 8 bytes (14 in saves from before `emission_rays`, 15 from before `sun_rays`, the missing read as 0: how they were shot) |
//! | `scene` | fingerprints of the scene and of the octree, leaves, beams, first flight saved |
//! | `books` | balances, the [`Budget`], every leaf's [`CellBudget`] (f64) |
//! | `intra` | intra-cell light: leaf, triangle, side, direction (u32), power (3 f64) each; the side's bit 0 is [`IntraKey::back`], its bits 8-15 255 less the [`IntraKey::piece`] (0, the whole part, in saves from before pieces) |
//! | `pending`, `gathered` | the beams, 3 f32 each |
//! | `ff.books`, `ff.intra`, `ff.pend`, `ff.gath` | the same for the first flight, if saved |
//! | `end` | the bytes before it (u64) |
//!
//! Writes are atomic: a temporary file in the destination's folder, flushed and synced, then
//! renamed over the destination, so a crash during a write leaves the previous file whole.

use crate::budget::{Budget, CellBudget};
use crate::cuts::MAX_CUTS;
use crate::error::{FiatError, Result};
use crate::intra::IntraKey;
use crate::reflectance::Normalisation;
use crate::scene::Scene;
use crate::solve::{Books, IntraLight, SolveOptions, Solver};
use glam::{DVec3, Vec3};
use std::borrow::Cow;
use std::io::{BufReader, BufWriter, Read, Write};
use std::path::Path;

/// The format version this build writes and reads.
pub const FORMAT_VERSION: u32 = 1;

/// The first bytes of every saved solve.
const MAGIC: [u8; 8] = *b"FIATSAVE";

/// Bytes of one saved intra-cell entry: four u32 and three f64.
const INTRA_ENTRY: usize = 16 + 24;

/// Bytes of one saved [`CellBudget`]: seven vectors of three f64 and the balance count.
const CELL_ENTRY: usize = 7 * 24 + 8;

/// Fields of the saved [`SolveOptions`].
const OPTION_FIELDS: usize = 16;

/// Fields of the saved options before `emission_rays` was appended.
const OPTION_FIELDS_V1: usize = 14;

/// Why a saved solve could not be written or read. Every variant names the file.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum CheckpointError {
    /// The system refused to open, read, write, sync or rename.
    #[error("{path}: {action}: {message}")]
    Io {
        /// The file.
        path: String,
        /// What was being done.
        action: &'static str,
        /// The system's kind of error.
        kind: std::io::ErrorKind,
        /// The system's message.
        message: String,
        /// The system's error (also [`std::error::Error::source`]).
        #[source]
        source: crate::error::IoSource,
    },
    /// The file is empty.
    #[error("{path}: the file is empty, not a saved FIAT solve")]
    Empty {
        /// The file.
        path: String,
    },
    /// The file does not start as a saved solve does.
    #[error("{path}: not a saved FIAT solve (it starts with {start}, not `FIATSAVE`)")]
    NotASave {
        /// The file.
        path: String,
        /// Its first bytes, in hex.
        start: String,
    },
    /// Written in a format version this build does not read.
    #[error("{path}: format version {found}; this build reads version {supported} only")]
    Version {
        /// The file.
        path: String,
        /// The version in the file.
        found: u32,
        /// [`FORMAT_VERSION`].
        supported: u32,
    },
    /// The file ends before the format does.
    #[error("{path}: truncated: it ends at byte {offset}, inside section `{section}`")]
    Truncated {
        /// The file.
        path: String,
        /// The section being read.
        section: String,
        /// Where the file ends.
        offset: u64,
    },
    /// A section is not the one the format has at this place.
    #[error("{path}: at byte {offset}: section `{found}` where the format has `{expected}`")]
    Section {
        /// The file.
        path: String,
        /// Where the section starts.
        offset: u64,
        /// The tag expected.
        expected: String,
        /// The tag found (non-ASCII bytes escaped).
        found: String,
    },
    /// A section's contents do not match its checksum: the file was damaged.
    #[error("{path}: section `{section}` at byte {offset} is damaged: checksum {stored:08x}, contents {computed:08x}")]
    Checksum {
        /// The file.
        path: String,
        /// The section.
        section: String,
        /// Where the section starts.
        offset: u64,
        /// The checksum stored.
        stored: u32,
        /// The checksum of what was read.
        computed: u32,
    },
    /// A section is intact but its contents cannot be this solve's.
    #[error("{path}: section `{section}`: {reason}")]
    Corrupt {
        /// The file.
        path: String,
        /// The section.
        section: String,
        /// What is wrong.
        reason: String,
    },
    /// Saved from another scene.
    #[error(
        "{path}: saved from another scene (fingerprint {saved:016x}; this scene's is {scene:016x})"
    )]
    OtherScene {
        /// The file.
        path: String,
        /// The fingerprint saved.
        saved: u64,
        /// [`Scene::fingerprint`] of the scene given.
        scene: u64,
    },
    /// Saved with other settings of the light transport.
    #[error("{path}: saved with `{field}` = {saved}, but {given} was asked for")]
    OtherOptions {
        /// The file.
        path: String,
        /// The option that differs.
        field: &'static str,
        /// Its saved value.
        saved: String,
        /// The value asked for.
        given: String,
    },
    /// Bytes follow the end of the saved solve.
    #[error("{path}: {bytes} bytes after the end of the saved solve")]
    Trailing {
        /// The file.
        path: String,
        /// How many.
        bytes: u64,
    },
    /// This machine stores numbers big-endian; the format's blocks are little-endian.
    #[error("{path}: saved solves are little-endian, and this machine is not")]
    BigEndian {
        /// The file.
        path: String,
    },
}

impl From<CheckpointError> for FiatError {
    fn from(e: CheckpointError) -> Self {
        FiatError::Checkpoint(Box::new(e))
    }
}

fn io_error(path: &str, action: &'static str, e: std::io::Error) -> CheckpointError {
    CheckpointError::Io {
        path: path.to_owned(),
        action,
        kind: e.kind(),
        message: e.to_string(),
        source: e.into(),
    }
}

/// A section tag: its name, space padded to 8 bytes.
fn tag(name: &str) -> [u8; 8] {
    let mut t = [b' '; 8];
    t[..name.len()].copy_from_slice(name.as_bytes());
    t
}

fn tag_name(t: &[u8]) -> String {
    t.escape_ascii().to_string().trim_end().to_owned()
}

impl Solver {
    /// Saves this solver's state between balances to `path` (atomically: the previous file
    /// stays whole until the new one is complete): options, the scene's fingerprint, the
    /// budgets, the intra-cell light and both beam arrays. [`Solver::resume`] continues from
    /// it exactly. The first flight is saved too if it was solved already. Returns the bytes
    /// written.
    pub fn checkpoint(&self, path: impl AsRef<Path>) -> Result<u64> {
        save(&state(self, self.solved_first_flight()), path.as_ref())
    }

    /// A copy of the state [`Solver::checkpoint`] saves (without the first flight), for
    /// another thread to write while this solver balances on. Costs a copy of the light field
    /// in time and memory.
    pub fn snapshot(&self) -> Result<Snapshot> {
        let s = state(self, None);
        Ok(Snapshot {
            state: State {
                options: s.options,
                scene: s.scene,
                own: s.own.into_owned()?,
                first: None,
            },
            balances: self.balances(),
        })
    }

    /// [`Solver::checkpoint`] with the first flight always saved (solved first if need be):
    /// everything shading needs, so a loaded solution shades without any balancing.
    pub fn save_solution(&self, path: impl AsRef<Path>) -> Result<u64> {
        save(&state(self, self.first_flight()), path.as_ref())
    }

    /// The solver saved in `path` for `scene`, with the options it was saved with, ready to
    /// continue (or to shade). Refuses a file of another scene, another format version, or one
    /// damaged in any byte.
    pub fn resume(scene: &Scene, path: impl AsRef<Path>) -> Result<Solver> {
        load(scene, path.as_ref(), None)
    }

    /// [`Solver::resume`] with `options`: those that shape the light (directions, sexels, octree,
    /// normalisation, beams, surfaces and emission rays) must be the saved ones, or the file is
    /// refused with the field named; the stopping rules (`threshold`, `max_balances`,
    /// `time_limit`, counted from now) and `memory_limit_bytes` are taken from `options`.
    pub fn resume_with(
        scene: &Scene,
        options: SolveOptions,
        path: impl AsRef<Path>,
    ) -> Result<Solver> {
        load(scene, path.as_ref(), Some(options))
    }
}

// ---------------------------------------------------------------------------------------------
// Encoding

/// The 8-byte fields of the saved options, in order.
fn encode_options(o: &SolveOptions) -> [u64; OPTION_FIELDS] {
    let normalisation = match o.normalisation {
        Normalisation::Exact => 0,
        Normalisation::Conserving => 1,
        Normalisation::UpperBound => 2,
    };
    [
        o.directions as u64,
        o.sexels as u64,
        o.max_objects as u64,
        u64::from(o.max_depth),
        o.threshold.to_bits(),
        normalisation,
        o.max_balances.map_or(u64::MAX, |m| m as u64),
        o.beam_rays as u64,
        u64::from(o.skip_empty),
        u64::from(o.max_intra_bounces),
        o.surface_samples as u64,
        u64::from(o.beam_footprints),
        o.memory_limit_bytes,
        o.time_limit.map_or(u64::MAX, |t| {
            t.as_nanos().min(u128::from(u64::MAX - 1)) as u64
        }),
        o.emission_rays as u64,
        o.sun_rays as u64,
    ]
}

/// The options of [`encode_options`]' fields, or the name of the field that cannot be one.
fn decode_options(f: &[u64; OPTION_FIELDS]) -> std::result::Result<SolveOptions, &'static str> {
    let size = |v: u64, name| usize::try_from(v).map_err(|_| name);
    let small = |v: u64, name| u32::try_from(v).map_err(|_| name);
    let flag = |v: u64, name| match v {
        0 => Ok(false),
        1 => Ok(true),
        _ => Err(name),
    };
    Ok(SolveOptions {
        directions: size(f[0], "directions")?,
        sexels: size(f[1], "sexels")?,
        max_objects: size(f[2], "max_objects")?,
        max_depth: small(f[3], "max_depth")?,
        threshold: f64::from_bits(f[4]),
        normalisation: match f[5] {
            0 => Normalisation::Exact,
            1 => Normalisation::Conserving,
            2 => Normalisation::UpperBound,
            _ => return Err("normalisation"),
        },
        max_balances: (f[6] != u64::MAX)
            .then(|| size(f[6], "max_balances"))
            .transpose()?,
        beam_rays: size(f[7], "beam_rays")?,
        skip_empty: flag(f[8], "skip_empty")?,
        max_intra_bounces: small(f[9], "max_intra_bounces")?,
        surface_samples: size(f[10], "surface_samples")?,
        beam_footprints: flag(f[11], "beam_footprints")?,
        memory_limit_bytes: f[12],
        time_limit: (f[13] != u64::MAX).then(|| std::time::Duration::from_nanos(f[13])),
        emission_rays: size(f[14], "emission_rays")?,
        sun_rays: size(f[15], "sun_rays")?,
    })
}

/// The first option that shapes the light and differs between `saved` and `given`.
fn shaping_difference(
    saved: &SolveOptions,
    given: &SolveOptions,
) -> Option<(&'static str, String, String)> {
    macro_rules! check {
        ($($field:ident),*) => {
            $(if saved.$field != given.$field {
                return Some((stringify!($field), format!("{:?}", saved.$field), format!("{:?}", given.$field)));
            })*
        };
    }
    check!(
        directions,
        sexels,
        max_objects,
        max_depth,
        normalisation,
        beam_rays,
        skip_empty,
        max_intra_bounces,
        surface_samples,
        beam_footprints,
        emission_rays,
        sun_rays
    );
    None
}

/// A fingerprint of the octree and the field's layout: a build whose octree differs refuses
/// the file even where the scene and the options are the same.
fn octree_fingerprint(solver: &Solver) -> u64 {
    let mut h = crc32fast::Hasher::new();
    let layout = solver.field().layout();
    for (i, leaf) in solver.octree().leaves().iter().enumerate() {
        for v in leaf.origin {
            h.update(&v.to_le_bytes());
        }
        h.update(&leaf.size.to_le_bytes());
        h.update(&leaf.depth.to_le_bytes());
        let slot = layout.slot(i).map_or(u64::MAX, |s| s as u64);
        h.update(&slot.to_le_bytes());
    }
    (u64::from(h.finalize()) << 32) | (layout.len() as u64 & 0xffff_ffff)
}

fn put_dvec3(out: &mut Vec<u8>, v: DVec3) {
    for c in v.to_array() {
        out.extend_from_slice(&c.to_le_bytes());
    }
}

fn budget_vectors(b: &Budget) -> [DVec3; 8] {
    [
        b.emitted,
        b.absorbed,
        b.escaped,
        b.unprocessed,
        b.normalisation_loss,
        b.truncation_loss,
        b.rounding,
        b.incident,
    ]
}

fn cell_vectors(c: &CellBudget) -> [DVec3; 7] {
    [
        c.emitted,
        c.received,
        c.absorbed,
        c.escaped,
        c.sent,
        c.unprocessed,
        c.normalisation_loss,
    ]
}

fn encode_books(solver: &Solver) -> Vec<u8> {
    let cells = solver.cells();
    let mut out = Vec::with_capacity(8 + 8 * 24 + cells.len() * CELL_ENTRY);
    out.extend_from_slice(&(solver.balances() as u64).to_le_bytes());
    for v in budget_vectors(solver.budget()) {
        put_dvec3(&mut out, v);
    }
    for c in cells {
        for v in cell_vectors(c) {
            put_dvec3(&mut out, v);
        }
        out.extend_from_slice(&u64::from(c.balances).to_le_bytes());
    }
    out
}

fn encode_intra(intra: &IntraLight) -> Vec<u8> {
    let mut out = Vec::with_capacity(intra.len() * INTRA_ENTRY);
    for (&(leaf, key), &power) in intra {
        let side = u32::from(key.back) | u32::from(IntraKey::WHOLE - key.piece) << 8;
        for v in [leaf, key.triangle, side, key.dir] {
            out.extend_from_slice(&v.to_le_bytes());
        }
        put_dvec3(&mut out, power);
    }
    out
}

// ---------------------------------------------------------------------------------------------
// Writing

/// Sections written to a file, with the running byte count.
struct Writer<W: Write> {
    out: W,
    written: u64,
}

impl<W: Write> Writer<W> {
    fn section(&mut self, name: &str, parts: &[&[u8]]) -> std::io::Result<()> {
        let t = tag(name);
        let len: u64 = parts.iter().map(|p| p.len() as u64).sum();
        let mut h = crc32fast::Hasher::new();
        h.update(&t);
        h.update(&len.to_le_bytes());
        self.out.write_all(&t)?;
        self.out.write_all(&len.to_le_bytes())?;
        for p in parts {
            h.update(p);
            self.out.write_all(p)?;
        }
        self.out.write_all(&h.finalize().to_le_bytes())?;
        self.written += 8 + 8 + len + 4;
        Ok(())
    }

    /// The books, intra-cell light and beams of one solver, under the tags `names`.
    fn light(&mut self, light: &LightParts<'_>, names: [&str; 4]) -> std::io::Result<()> {
        self.section(names[0], &[&light.books])?;
        self.section(names[1], &[&light.intra])?;
        self.section(names[2], &[bytemuck::cast_slice(&light.pending)])?;
        self.section(names[3], &[bytemuck::cast_slice(&light.gathered)])
    }
}

/// One solver's light as the file holds it: books and intra-cell light encoded, the beams
/// borrowed from the solver or owned by a [`Snapshot`].
struct LightParts<'a> {
    books: Vec<u8>,
    intra: Vec<u8>,
    pending: Cow<'a, [Vec3]>,
    gathered: Cow<'a, [Vec3]>,
}

/// A saved solve before it is written: the encoded options and scene sections, and the light
/// of the solver and of its first flight.
struct State<'a> {
    options: Vec<u8>,
    scene: Vec<u8>,
    own: LightParts<'a>,
    first: Option<LightParts<'a>>,
}

fn light_parts(solver: &Solver) -> LightParts<'_> {
    LightParts {
        books: encode_books(solver),
        intra: encode_intra(solver.intra_light()),
        pending: Cow::Borrowed(solver.field().pending()),
        gathered: Cow::Borrowed(solver.field().gathered()),
    }
}

/// `solver`'s state (and `first`'s light, if given), borrowing the beams.
fn state<'a>(solver: &'a Solver, first: Option<&'a Solver>) -> State<'a> {
    let options = encode_options(solver.options())
        .iter()
        .flat_map(|v| v.to_le_bytes())
        .collect();
    let scene = [
        solver.scene_fingerprint(),
        octree_fingerprint(solver),
        solver.octree().leaves().len() as u64,
        solver.field().layout().len() as u64,
        u64::from(first.is_some()),
    ]
    .iter()
    .flat_map(|v| v.to_le_bytes())
    .collect();
    State {
        options,
        scene,
        own: light_parts(solver),
        first: first.map(light_parts),
    }
}

/// [`Solver::checkpoint`] of `solver`'s books (a slice's: every slice's) with the whole
/// field's beams `pending` and `gathered` (the slices assembled), without a first flight.
pub(crate) fn save_with_beams(
    solver: &Solver,
    pending: &[Vec3],
    gathered: &[Vec3],
    path: &Path,
) -> Result<u64> {
    let len = solver.field().layout().len();
    if pending.len() != len || gathered.len() != len {
        return Err(FiatError::InvalidOption {
            field: "assembled light field",
            value: format!(
                "{} pending and {} gathered beams",
                pending.len(),
                gathered.len()
            ),
            bound: format!("{len} beams each"),
        });
    }
    let mut s = state(solver, None);
    s.own.pending = Cow::Borrowed(pending);
    s.own.gathered = Cow::Borrowed(gathered);
    save(&s, path)
}

/// An owned copy of `beams`, or the allocation's refusal.
fn copied(beams: &[Vec3]) -> Result<Vec<Vec3>> {
    let mut out = Vec::new();
    out.try_reserve_exact(beams.len())
        .map_err(|_| FiatError::AllocationFailed {
            what: "a snapshot of the light field",
            bytes: std::mem::size_of_val(beams) as u64,
        })?;
    out.extend_from_slice(beams);
    Ok(out)
}

impl LightParts<'_> {
    fn into_owned(self) -> Result<LightParts<'static>> {
        Ok(LightParts {
            books: self.books,
            intra: self.intra,
            pending: Cow::Owned(copied(&self.pending)?),
            gathered: Cow::Owned(copied(&self.gathered)?),
        })
    }
}

impl State<'_> {
    fn bytes(&self) -> u64 {
        let light = |l: &LightParts<'_>| {
            4 * 20
                + (l.books.len() + l.intra.len()) as u64
                + std::mem::size_of_val(&*l.pending) as u64
                + std::mem::size_of_val(&*l.gathered) as u64
        };
        12 + 20 * 3
            + (self.options.len() + self.scene.len() + 8) as u64
            + light(&self.own)
            + self.first.as_ref().map_or(0, light)
    }
}

/// A copy of a solver's state taken between balances ([`Solver::snapshot`]), to be written
/// ([`Snapshot::write`]) by another thread while the solve goes on: a checkpoint whose cost
/// to the solve is a copy of the light field.
pub struct Snapshot {
    state: State<'static>,
    balances: usize,
}

impl std::fmt::Debug for Snapshot {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Snapshot")
            .field("balances", &self.balances)
            .field("bytes", &self.bytes())
            .finish_non_exhaustive()
    }
}

impl Snapshot {
    /// Writes the snapshot to `path` as [`Solver::checkpoint`] would have when it was taken
    /// (atomically); returns the bytes written.
    pub fn write(&self, path: impl AsRef<Path>) -> Result<u64> {
        save(&self.state, path.as_ref())
    }

    /// The balances the solver had made when the snapshot was taken.
    #[must_use]
    pub fn balances(&self) -> usize {
        self.balances
    }

    /// The size of the file it writes, in bytes.
    #[must_use]
    pub fn bytes(&self) -> u64 {
        self.state.bytes()
    }
}

const OWN: [&str; 4] = ["books", "intra", "pending", "gathered"];
const FIRST: [&str; 4] = ["ff.books", "ff.intra", "ff.pend", "ff.gath"];

fn write_all<W: Write>(out: W, state: &State<'_>) -> std::io::Result<(W, u64)> {
    let mut w = Writer { out, written: 0 };
    w.out.write_all(&MAGIC)?;
    w.out.write_all(&FORMAT_VERSION.to_le_bytes())?;
    w.written = 12;
    w.section("options", &[&state.options])?;
    w.section("scene", &[&state.scene])?;
    w.light(&state.own, OWN)?;
    if let Some(f) = &state.first {
        w.light(f, FIRST)?;
    }
    let before = w.written;
    w.section("end", &[&before.to_le_bytes()])?;
    Ok((w.out, w.written))
}

fn save(state: &State<'_>, path: &Path) -> Result<u64> {
    let name = path.display().to_string();
    if cfg!(target_endian = "big") {
        return Err(CheckpointError::BigEndian { path: name }.into());
    }
    let dir = match path.parent() {
        Some(d) if !d.as_os_str().is_empty() => d,
        _ => Path::new("."),
    };
    let mut builder = tempfile::Builder::new();
    builder.prefix(".fiat-save-").suffix(".tmp");
    #[cfg(unix)]
    {
        // As a file created plainly: read-write for all, less the user's umask (tempfile's
        // default is owner only).
        use std::os::unix::fs::PermissionsExt;
        builder.permissions(std::fs::Permissions::from_mode(0o666));
    }
    let tmp = builder
        .tempfile_in(dir)
        .map_err(|e| io_error(&name, "create a temporary file beside it", e))?;
    let (out, written) = write_all(BufWriter::with_capacity(1 << 20, tmp.as_file()), state)
        .map_err(|e| io_error(&name, "write", e))?;
    out.into_inner()
        .map_err(|e| io_error(&name, "write", e.into_error()))?
        .sync_all()
        .map_err(|e| io_error(&name, "sync", e))?;
    // The rename is atomic: readers see the old file or the new one, never a part.
    tmp.persist(path)
        .map_err(|e| io_error(&name, "rename the temporary file over it", e.error))?;
    #[cfg(unix)]
    if let Ok(d) = std::fs::File::open(dir) {
        // Makes the rename itself durable; a filesystem that cannot sync folders still has
        // the whole file.
        let _ = d.sync_all();
    }
    Ok(written)
}

// ---------------------------------------------------------------------------------------------
// Reading

/// A file read section by section, each checked against its checksum.
struct Reader {
    file: BufReader<std::fs::File>,
    path: String,
    offset: u64,
    len: u64,
}

impl Reader {
    fn truncated(&self, section: &str) -> CheckpointError {
        CheckpointError::Truncated {
            path: self.path.clone(),
            section: section.to_owned(),
            offset: self.len,
        }
    }

    fn exact(&mut self, buf: &mut [u8], section: &str) -> std::result::Result<(), CheckpointError> {
        if self.len - self.offset < buf.len() as u64 {
            return Err(self.truncated(section));
        }
        self.file
            .read_exact(buf)
            .map_err(|e| io_error(&self.path, "read", e))?;
        self.offset += buf.len() as u64;
        Ok(())
    }

    /// Reads the header of section `name`; returns its payload length and the running
    /// checksum, with the start offset.
    fn open(
        &mut self,
        name: &str,
    ) -> std::result::Result<(u64, crc32fast::Hasher, u64), CheckpointError> {
        let start = self.offset;
        let mut head = [0u8; 16];
        self.exact(&mut head, name)?;
        let expected = tag(name);
        if head[..8] != expected {
            return Err(CheckpointError::Section {
                path: self.path.clone(),
                offset: start,
                expected: name.to_owned(),
                found: tag_name(&head[..8]),
            });
        }
        let len = u64::from_le_bytes(head[8..].try_into().unwrap_or_default());
        if len > (self.len - self.offset).saturating_sub(4) {
            // A length beyond the file: cut short, or a damaged length.
            return Err(self.truncated(name));
        }
        let mut h = crc32fast::Hasher::new();
        h.update(&head);
        Ok((len, h, start))
    }

    fn close(
        &mut self,
        name: &str,
        h: crc32fast::Hasher,
        start: u64,
    ) -> std::result::Result<(), CheckpointError> {
        let mut crc = [0u8; 4];
        self.exact(&mut crc, name)?;
        let stored = u32::from_le_bytes(crc);
        let computed = h.finalize();
        if stored != computed {
            return Err(CheckpointError::Checksum {
                path: self.path.clone(),
                section: name.to_owned(),
                offset: start,
                stored,
                computed,
            });
        }
        Ok(())
    }

    /// A whole small section, checked.
    fn section(&mut self, name: &str) -> std::result::Result<Vec<u8>, CheckpointError> {
        let (len, mut h, start) = self.open(name)?;
        let mut payload = vec![0u8; len as usize];
        self.exact(&mut payload, name)?;
        h.update(&payload);
        self.close(name, h, start)?;
        Ok(payload)
    }

    /// A section read in place into `into`, whose length it must have.
    fn section_into(
        &mut self,
        name: &str,
        into: &mut [u8],
    ) -> std::result::Result<(), CheckpointError> {
        let (len, mut h, start) = self.open(name)?;
        if len != into.len() as u64 {
            return Err(self.corrupt(
                name,
                format!(
                    "{len} bytes of beams, where the scene and options make {}",
                    into.len()
                ),
            ));
        }
        self.exact(into, name)?;
        h.update(into);
        self.close(name, h, start)
    }

    fn corrupt(&self, section: &str, reason: String) -> CheckpointError {
        CheckpointError::Corrupt {
            path: self.path.clone(),
            section: section.to_owned(),
            reason,
        }
    }
}

/// Little-endian numbers read off a checked payload of known length.
struct Fields<'a>(&'a [u8]);

impl Fields<'_> {
    fn u64(&mut self) -> u64 {
        let (head, rest) = self.0.split_at(8);
        self.0 = rest;
        u64::from_le_bytes(head.try_into().unwrap_or_default())
    }

    fn u32(&mut self) -> u32 {
        let (head, rest) = self.0.split_at(4);
        self.0 = rest;
        u32::from_le_bytes(head.try_into().unwrap_or_default())
    }

    fn dvec3(&mut self) -> DVec3 {
        DVec3::new(
            f64::from_bits(self.u64()),
            f64::from_bits(self.u64()),
            f64::from_bits(self.u64()),
        )
    }
}

fn read_books(
    r: &mut Reader,
    name: &str,
    leaves: usize,
) -> std::result::Result<(usize, Budget, Vec<CellBudget>), CheckpointError> {
    let payload = r.section(name)?;
    let want = 8 + 8 * 24 + leaves * CELL_ENTRY;
    if payload.len() != want {
        return Err(r.corrupt(
            name,
            format!("{} bytes, where {leaves} leaves make {want}", payload.len()),
        ));
    }
    let mut f = Fields(&payload);
    let balances =
        usize::try_from(f.u64()).map_err(|_| r.corrupt(name, "balances out of range".into()))?;
    let budget = Budget {
        emitted: f.dvec3(),
        absorbed: f.dvec3(),
        escaped: f.dvec3(),
        unprocessed: f.dvec3(),
        normalisation_loss: f.dvec3(),
        truncation_loss: f.dvec3(),
        rounding: f.dvec3(),
        incident: f.dvec3(),
    };
    let mut cells = Vec::with_capacity(leaves);
    for _ in 0..leaves {
        let mut c = CellBudget {
            emitted: f.dvec3(),
            received: f.dvec3(),
            absorbed: f.dvec3(),
            escaped: f.dvec3(),
            sent: f.dvec3(),
            unprocessed: f.dvec3(),
            normalisation_loss: f.dvec3(),
            ..CellBudget::default()
        };
        c.balances = u32::try_from(f.u64())
            .map_err(|_| r.corrupt(name, "a leaf's balances out of range".into()))?;
        cells.push(c);
    }
    Ok((balances, budget, cells))
}

fn read_intra(
    r: &mut Reader,
    name: &str,
    leaves: usize,
    triangles: usize,
) -> std::result::Result<IntraLight, CheckpointError> {
    let payload = r.section(name)?;
    if payload.len() % INTRA_ENTRY != 0 {
        return Err(r.corrupt(
            name,
            format!(
                "{} bytes, not a whole number of {INTRA_ENTRY}-byte entries",
                payload.len()
            ),
        ));
    }
    let mut intra = IntraLight::new();
    let mut f = Fields(&payload);
    for i in 0..payload.len() / INTRA_ENTRY {
        let leaf = f.u32();
        let triangle = f.u32();
        let side = f.u32();
        let dir = f.u32();
        let power = f.dvec3();
        let (back, piece) = (side & 0xff, IntraKey::WHOLE - (side >> 8 & 0xff) as u8);
        if leaf as usize >= leaves
            || triangle as usize >= triangles
            || back > 1
            || side >> 16 != 0
            || !(piece == IntraKey::WHOLE || usize::from(piece) < 1 << MAX_CUTS)
        {
            return Err(r.corrupt(
                name,
                format!(
                    "entry {i}: leaf {leaf}, triangle {triangle}, side {side:#x} outside the scene"
                ),
            ));
        }
        let key = IntraKey {
            triangle,
            back: back == 1,
            piece,
            dir,
        };
        // Light is additive: entries of one key (none are written twice) add.
        *intra.entry((leaf, key)).or_default() += power;
    }
    Ok(intra)
}

/// Fills `solver` (prepared, dark) with the light saved under `names`.
fn read_light(
    r: &mut Reader,
    solver: &mut Solver,
    names: [&str; 4],
    triangles: usize,
) -> std::result::Result<(), CheckpointError> {
    let leaves = solver.octree().leaves().len();
    let (balances, budget, cells) = read_books(r, names[0], leaves)?;
    let intra = read_intra(r, names[1], leaves, triangles)?;
    let (pending, gathered) = solver.beams_mut();
    r.section_into(names[2], bytemuck::cast_slice_mut(pending))?;
    r.section_into(names[3], bytemuck::cast_slice_mut(gathered))?;
    solver.restore(Books {
        budget,
        cells,
        balances,
        intra,
    });
    Ok(())
}

/// The options saved in `path`, read without loading the light: what a caller needs to size
/// or describe a saved solve before loading it.
pub fn saved_options(path: impl AsRef<Path>) -> Result<SolveOptions> {
    Ok(open(path.as_ref())?.1)
}

/// `path` opened, its start, version and options checked and read.
fn open(path: &Path) -> Result<(Reader, SolveOptions)> {
    let name = path.display().to_string();
    if cfg!(target_endian = "big") {
        return Err(CheckpointError::BigEndian { path: name }.into());
    }
    let file = std::fs::File::open(path).map_err(|e| io_error(&name, "open", e))?;
    let len = file
        .metadata()
        .map_err(|e| io_error(&name, "read the size", e))?
        .len();
    if len == 0 {
        return Err(CheckpointError::Empty { path: name }.into());
    }
    let mut r = Reader {
        file: BufReader::with_capacity(1 << 16, file),
        path: name.clone(),
        offset: 0,
        len,
    };
    let mut magic = [0u8; 8];
    let got = (len as usize).min(8);
    r.exact(&mut magic[..got], "the start")?;
    if magic[..got] != MAGIC[..got] {
        let start: Vec<String> = magic[..got].iter().map(|b| format!("{b:02x}")).collect();
        return Err(CheckpointError::NotASave {
            path: name,
            start: start.join(" "),
        }
        .into());
    }
    if got < 8 {
        return Err(r.truncated("the start").into());
    }
    let mut version = [0u8; 4];
    r.exact(&mut version, "the version")?;
    let found = u32::from_le_bytes(version);
    if found != FORMAT_VERSION {
        return Err(CheckpointError::Version {
            path: name,
            found,
            supported: FORMAT_VERSION,
        }
        .into());
    }
    let payload = r.section("options")?;
    let count = payload.len() / 8;
    if payload.len() % 8 != 0 || !(OPTION_FIELDS_V1..=OPTION_FIELDS).contains(&count) {
        return Err(r
            .corrupt(
                "options",
                format!(
                    "{} bytes, not {} (or {})",
                    payload.len(),
                    OPTION_FIELDS * 8,
                    OPTION_FIELDS_V1 * 8
                ),
            )
            .into());
    }
    let mut f = Fields(&payload);
    // A field the save predates is 0: the behaviour its build had.
    let fields: [u64; OPTION_FIELDS] = std::array::from_fn(|i| if i < count { f.u64() } else { 0 });
    let saved = decode_options(&fields)
        .map_err(|field| r.corrupt("options", format!("`{field}` out of range")))?;
    saved
        .validate()
        .map_err(|e| r.corrupt("options", e.to_string()))?;
    Ok((r, saved))
}

fn load(scene: &Scene, path: &Path, given: Option<SolveOptions>) -> Result<Solver> {
    let (mut r, saved) = open(path)?;
    let name = r.path.clone();
    let len = r.len;
    let payload = r.section("scene")?;
    if payload.len() != 5 * 8 {
        return Err(r
            .corrupt("scene", format!("{} bytes, not 40", payload.len()))
            .into());
    }
    let mut f = Fields(&payload);
    let (fingerprint, octree, leaves, beams, has_first) =
        (f.u64(), f.u64(), f.u64(), f.u64(), f.u64());
    if fingerprint != scene.fingerprint() {
        return Err(CheckpointError::OtherScene {
            path: name,
            saved: fingerprint,
            scene: scene.fingerprint(),
        }
        .into());
    }
    let options = match given {
        None => saved,
        Some(given) => {
            if let Some((field, saved, given)) = shaping_difference(&saved, &given) {
                return Err(CheckpointError::OtherOptions {
                    path: name,
                    field,
                    saved,
                    given,
                }
                .into());
            }
            given
        }
    };
    let mut solver = Solver::prepare(scene, options, false, None)?;
    let built = (
        octree_fingerprint(&solver),
        solver.octree().leaves().len() as u64,
        solver.field().layout().len() as u64,
    );
    if built != (octree, leaves, beams) {
        return Err(r
            .corrupt(
                "scene",
                format!(
                    "saved for an octree of {leaves} leaves and {beams} beams; this build makes {} leaves and {} beams (or another arrangement) from the same scene and options",
                    built.1, built.2
                ),
            )
            .into());
    }
    if has_first > 1 {
        return Err(r
            .corrupt("scene", format!("first-flight flag {has_first}"))
            .into());
    }
    let triangles = scene.triangles.len();
    read_light(&mut r, &mut solver, OWN, triangles)?;
    if has_first == 1 {
        if let Some(first) = solver.prepare_first_flight() {
            let mut first = first?;
            read_light(&mut r, &mut first, FIRST, triangles)?;
            solver.set_first_flight(first);
        }
    }
    let before = r.offset;
    let payload = r.section("end")?;
    if payload.len() != 8
        || u64::from_le_bytes(payload[..].try_into().unwrap_or_default()) != before
    {
        return Err(r
            .corrupt(
                "end",
                format!("does not count the {before} bytes before it"),
            )
            .into());
    }
    if r.offset < len {
        return Err(CheckpointError::Trailing {
            path: name,
            bytes: len - r.offset,
        }
        .into());
    }
    Ok(solver)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A save of `scene` solved under `options`, written as builds that saved `fields` option
    /// fields wrote it, opens as those options and resumes as the solve it was; under `other`
    /// (which differs in `field` alone) it is refused, by that field's name.
    fn an_old_save_resumes(
        scene: &str,
        options: SolveOptions,
        fields: usize,
        other: SolveOptions,
        field: &str,
    ) {
        let scene = crate::scenes::by_name(scene).expect("a built-in scene");
        let mut solver = Solver::new(&scene, options).expect("valid options");
        solver.solve();
        let mut old = state(&solver, None);
        old.options.truncate(fields * 8);
        let dir = tempfile::tempdir().expect("a temporary folder");
        let path = dir.path().join("old.fiat");
        let file = std::fs::File::create(&path).expect("created");
        let (out, _) = write_all(BufWriter::new(file), &old).expect("written");
        out.into_inner().expect("flushed");
        let (_, saved) = open(&path).expect("an old save opens");
        assert_eq!(saved, *solver.options());
        let back = Solver::resume_with(&scene, options, &path).expect("resumes");
        assert_eq!(back.field().pending(), solver.field().pending());
        let e = match Solver::resume_with(&scene, other, &path) {
            Ok(_) => panic!("another {field} was accepted"),
            Err(e) => e,
        };
        assert!(e.to_string().contains(field), "{e}");
    }

    /// Options small enough for a quick solve, their first flights as builds before
    /// `emission_rays` and `sun_rays` made them (along the D directions, as beams).
    fn old_options() -> SolveOptions {
        SolveOptions {
            directions: 12,
            sexels: 2,
            max_depth: 1,
            emission_rays: 0,
            sun_rays: 0,
            max_balances: Some(3),
            ..SolveOptions::default()
        }
    }

    /// A save from before `emission_rays` (14 option fields) reads them as 0.
    #[test]
    fn a_save_from_before_emission_rays_reads_them_as_zero_and_resumes() {
        let options = old_options();
        let other = SolveOptions {
            emission_rays: 1024,
            ..options
        };
        an_old_save_resumes("scene2a", options, OPTION_FIELDS_V1, other, "emission_rays");
    }

    /// A save from before `sun_rays` (15 option fields) was made with the sun's light as
    /// beams: it reads as `sun_rays` 0, resumes so, and refuses shot sunlight by name.
    #[test]
    fn a_save_from_before_sun_rays_reads_them_as_zero_and_resumes() {
        let options = SolveOptions {
            emission_rays: 1024,
            ..old_options()
        };
        let other = SolveOptions {
            sun_rays: 256,
            ..options
        };
        an_old_save_resumes("scene1", options, OPTION_FIELDS - 1, other, "sun_rays");
    }

    /// The Cornell box's blocks stand on its floor and divide the floor's parts in their
    /// cells: its intra-cell light is kept per piece, saved and read back so; a save from
    /// before pieces (a side field of 0 or 1) reads as light spread over the whole part.
    #[test]
    fn the_pieces_of_intra_cell_light_are_saved_and_old_saves_read_as_whole_parts() {
        let scene = crate::scenes::by_name("cornell").expect("a built-in scene");
        let options = SolveOptions {
            directions: 48,
            sexels: 2,
            max_depth: 3,
            max_balances: Some(40),
            ..SolveOptions::default()
        };
        let mut solver = Solver::new(&scene, options).expect("valid options");
        solver.solve();
        let pieces = solver
            .intra_light()
            .keys()
            .filter(|(_, k)| k.piece != IntraKey::WHOLE)
            .count();
        assert!(pieces > 0, "no intra-cell light on a divided part");
        let dir = tempfile::tempdir().expect("a temporary folder");
        let write = |state: &State<'_>, name: &str| {
            let path = dir.path().join(name);
            let file = std::fs::File::create(&path).expect("created");
            let (out, _) = write_all(BufWriter::new(file), state).expect("written");
            out.into_inner().expect("flushed");
            path
        };
        let path = write(&state(&solver, None), "new.fiat");
        let back = Solver::resume_with(&scene, options, &path).expect("resumes");
        assert_eq!(back.intra_light(), solver.intra_light());
        // The intra section as builds before pieces wrote it: the side field is `back` alone.
        let mut old = state(&solver, None);
        let mut intra = old.own.intra.clone();
        for entry in intra.chunks_exact_mut(INTRA_ENTRY) {
            entry[9] = 0; // bits 8-15 of the side, the third u32
        }
        old.own.intra = intra;
        let path = write(&old, "old.fiat");
        let back = Solver::resume_with(&scene, options, &path).expect("an old save resumes");
        let mut merged = IntraLight::new();
        for (&(leaf, k), &p) in solver.intra_light() {
            let whole = IntraKey {
                piece: IntraKey::WHOLE,
                ..k
            };
            *merged.entry((leaf, whole)).or_default() += p;
        }
        assert_eq!(back.intra_light().len(), merged.len());
        for (key, p) in back.intra_light() {
            let want = merged[key];
            assert!((*p - want).abs().max_element() <= 1e-12 * want.abs().max_element());
        }
    }
}

//! Cross-rheometer data (`docs/cross-rheometer.md`; the accepted files and the column
//! mapping: `docs/experiments-files.md`): from an uploaded file to the same
//! [`Point`](crate::series::Point) series the models produce, with provenance.
//!
//! - [`ingest`]: the one entry point of an upload (API and `shearlab convert`): decode, read,
//!   convert, or preview what was read;
//! - [`decode`]: bytes to text (UTF-8, or UTF-8/UTF-16 with a byte-order mark; anything else
//!   is refused, never guessed);
//! - [`table`]: the input layouts (CSV, instrument text exports with label columns, units in
//!   a row or in the header cells, intervals and `[step]` sections, this service's JSON
//!   export form) to one table of numbers, with the decimal separator detected and ambiguity
//!   refused; TA TRIOS's JSON export ([`trios_json`]) and RheoML ([`rheoml`]) to the same
//!   blocks ([`structured`]);
//! - [`columns`]: which column is which channel (explicit mapping, instrument profile,
//!   aliases), and the units each channel takes;
//! - [`daq`]: a six-axis sensor's raw voltages (a DAQ export) to the forces on the stage
//!   axes, through the profile's calibration;
//! - [`convert`]: θ, intervals, strain, forces to viscosities, η12_SS, noise;
//! - [`program`]: a flow program's run (forces on the stage axes, optional positions) to
//!   points in the frame of the velocity at each sample;
//! - [`rotational`]: a conventional rotational rheometer's reversal (θ = 180) or continued
//!   shear (θ = 0): the geometry, each block's shear, which blocks are the preshear and the
//!   rotation;
//! - [`summary`]: the features of the uploaded angles, with standard errors;
//! - [`trajectory`]: the stage displacements that realise a protocol, and the stroke check.
//!
//! Pure and synchronous, like the rest of the physics. Every error names the line and the
//! column (field number, 1-based) it comes from; a file's problems are collected (up to
//! [`MAX_PROBLEMS`]) into one [`Rejected`], not stopped at the first.

pub mod blocks;
pub mod columns;
pub mod convert;
pub mod daq;
pub mod decode;
pub mod ingest;
mod json_form;
mod layout;
pub mod program;
mod rheoml;
pub mod rotational;
mod structured;
pub mod summary;
pub mod table;
pub mod trajectory;
mod trios_json;

use std::fmt;

/// What is wrong with an uploaded file.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum DataErrorKind {
    /// Not UTF-8, or UTF-16 without a byte-order mark, or binary.
    Encoding,
    /// Nothing but white space.
    Empty,
    /// Broken structure: JSON syntax, rows of the wrong length, no header.
    Syntax,
    /// A required column missing, or two columns for one channel.
    Column,
    /// A unit that is not known for its channel.
    Unit,
    /// A value that is not a finite number, or missing.
    Value,
    /// Time that does not increase.
    Order,
    /// Something that could be read two ways (decimal separator, η12_SS source, θ).
    Ambiguous,
    /// Valid data that does not fit the job (an angle it does not have, no preshear and no
    /// η12_SS, too few rows).
    Protocol,
    /// Over the size limits.
    TooLarge,
}

impl DataErrorKind {
    pub fn as_str(self) -> &'static str {
        match self {
            DataErrorKind::Encoding => "encoding",
            DataErrorKind::Empty => "empty",
            DataErrorKind::Syntax => "syntax",
            DataErrorKind::Column => "column",
            DataErrorKind::Unit => "unit",
            DataErrorKind::Value => "value",
            DataErrorKind::Order => "order",
            DataErrorKind::Ambiguous => "ambiguous",
            DataErrorKind::Protocol => "protocol",
            DataErrorKind::TooLarge => "too_large",
        }
    }
}

/// An error with its place in the file (1-based line and column) when it has one.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct DataError {
    pub kind: DataErrorKind,
    pub line: Option<usize>,
    pub column: Option<usize>,
    /// What the column holds (`time`, `F_parallel`, ...) or the parameter, when known.
    pub field: Option<String>,
    pub message: String,
}

impl DataError {
    pub fn new(kind: DataErrorKind, message: impl Into<String>) -> DataError {
        DataError {
            kind,
            line: None,
            column: None,
            field: None,
            message: message.into(),
        }
    }

    pub fn at(mut self, line: usize, column: Option<usize>) -> DataError {
        self.line = Some(line);
        self.column = column;
        self
    }

    pub fn field(mut self, field: impl Into<String>) -> DataError {
        self.field = Some(field.into());
        self
    }
}

impl fmt::Display for DataError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match (self.line, self.column) {
            (Some(l), Some(c)) => write!(f, "line {l}, column {c}: ")?,
            (Some(l), None) => write!(f, "line {l}: ")?,
            _ => {}
        }
        f.write_str(&self.message)
    }
}

impl std::error::Error for DataError {}

/// Most problems reported for one file; the rest are counted.
pub const MAX_PROBLEMS: usize = 50;

/// Why a file was refused: its problems in file order (those without a line first), at most
/// [`MAX_PROBLEMS`], and how many more there were.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Rejected {
    pub errors: Vec<DataError>,
    pub omitted: usize,
}

impl Rejected {
    /// The class of the rejection: its first problem's.
    pub fn kind(&self) -> DataErrorKind {
        self.errors
            .first()
            .map_or(DataErrorKind::Syntax, |e| e.kind)
    }
}

impl From<DataError> for Rejected {
    fn from(e: DataError) -> Rejected {
        Rejected {
            errors: vec![e],
            omitted: 0,
        }
    }
}

impl fmt::Display for Rejected {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let n = self.errors.len() + self.omitted;
        if n > 1 {
            write!(f, "{n} problems: ")?;
        }
        for (k, e) in self.errors.iter().enumerate() {
            if k > 0 {
                f.write_str("; ")?;
            }
            write!(f, "{e}")?;
        }
        if self.omitted > 0 {
            write!(f, "; and {} more", self.omitted)?;
        }
        Ok(())
    }
}

impl std::error::Error for Rejected {}

/// Problems found while reading a file, kept up to [`MAX_PROBLEMS`].
#[derive(Debug, Default)]
pub struct Problems {
    errors: Vec<DataError>,
    omitted: usize,
}

impl Problems {
    pub fn push(&mut self, e: DataError) {
        if self.errors.len() < MAX_PROBLEMS {
            self.errors.push(e);
        } else {
            self.omitted += 1;
        }
    }

    pub fn is_empty(&self) -> bool {
        self.errors.is_empty()
    }

    pub fn len(&self) -> usize {
        self.errors.len() + self.omitted
    }

    /// Full: later problems would only be counted.
    pub fn full(&self) -> bool {
        self.errors.len() >= MAX_PROBLEMS
    }

    /// `Ok(value)` when nothing was found, else the problems sorted by line.
    pub fn result<T>(mut self, value: T) -> Result<T, Rejected> {
        match self.rejected() {
            None => Ok(value),
            Some(r) => Err(r),
        }
    }

    /// The problems so far (taken: the collector is empty after), sorted by line.
    pub fn rejected(&mut self) -> Option<Rejected> {
        if self.errors.is_empty() {
            return None;
        }
        let mut errors = std::mem::take(&mut self.errors);
        errors.sort_by_key(|e| (e.line.unwrap_or(0), e.column.unwrap_or(0)));
        Some(Rejected {
            errors,
            omitted: std::mem::take(&mut self.omitted),
        })
    }
}

/// 1-based (line, column in characters) of a byte offset in `text`.
pub fn line_col(text: &str, offset: usize) -> (usize, usize) {
    let mut end = offset.min(text.len());
    while !text.is_char_boundary(end) {
        end -= 1;
    }
    let before = &text[..end];
    let line = before.matches('\n').count() + 1;
    let col = before.rsplit('\n').next().map_or(0, |l| l.chars().count()) + 1;
    (line, col)
}

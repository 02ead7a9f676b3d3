//! The query parameters of the experiment routes as typed structs (`api::query`): uploads
//! and previews, an upload's series, the stage trajectory. Each is read before the handler's
//! own reading of the parameters, so that what the document states (derived from these
//! structs) is what the server refuses; the handlers read the same text afterwards (an
//! upload's parameters may also come as multipart fields).

use serde::Deserialize;

use super::figures::Angles;
use super::jobs::Format;
use super::query::{Choice, Finite, Int, OneOf, Positive};
use crate::experiment::columns::ForceAxes;
use crate::experiment::decode::Encoding;
use crate::experiment::table::Decimal;

/// `DecimalChoice` as a query parameter (an alias: the document derives from it).
type DecimalChoiceWord = OneOf<DecimalChoice>;
/// `Encoding` as a query parameter (an alias: the document derives from it).
type EncodingWord = OneOf<Encoding>;
/// `ForceAxes` as a query parameter (an alias: the document derives from it).
type ForceAxesWord = OneOf<ForceAxes>;
/// `Format` as a query parameter (an alias: the document derives from it).
type FormatWord = OneOf<Format>;

/// A whole number from 0 (a program's index).
type Index = Int<0, { i64::MAX }>;
/// A block number as the preview numbers them (from 1).
type Block = Int<1, { i64::MAX }>;

/// The parameters of `POST /api/v1/jobs/{id}/data` and of its preview.
#[derive(Debug, Deserialize, utoipa::IntoParams)]
#[serde(deny_unknown_fields)]
#[into_params(parameter_in = Query)]
pub struct UploadParams {
    /// Angle of the file, or one per block (`90,180`); else a theta_deg column, block metadata, or the job's only angle
    #[param(inline)]
    pub theta_deg: Option<Angles>,
    /// A program job's file: the index of its program in protocol.programs (from 0; default the job's only program)
    #[param(inline)]
    pub program: Option<Index>,
    /// Time of the rotation on the file's clock, s (default 0; with a preshear block and a rotation block, on the rotation block's clock); earlier rows are the preshear
    #[param(inline)]
    pub rotation_at_s: Option<Finite>,
    /// A rotational rheometer's file: the block (1-based, as the preview numbers them) that is the preshear; default: the constant-rate block before the first one that reverses (θ = 180) or continues (θ = 0) its rate
    #[param(inline)]
    pub preshear_block: Option<Block>,
    /// A rotational rheometer's file: the block that is the rotation (default: the block after the preshear block)
    #[param(inline)]
    pub rotation_block: Option<Block>,
    /// Steady preshear viscosity, Pa·s, when the file has no preshear rows
    #[param(inline)]
    pub eta12_ss_pa_s: Option<Finite>,
    /// auto (default: detected, ambiguity is an error), point or comma
    #[param(inline)]
    pub decimal: Option<DecimalChoiceWord>,
    /// Explicit mapping, wins over the job's instrument_profile and the aliases: `F_parallel:Force parallel,F_perp:Kraft 2 [mN]` (channels time, F_parallel, F_perp, Fx, Fz, x, z, theta_deg, index; for a rotational rheometer shear_stress, shear_rate, viscosity, strain, torque, deflection_angle; an optional [unit] for files without one)
    #[param(inline)]
    pub columns: Option<String>,
    /// For Fx/Fz columns: flow (the sensor turns with the flow) or stage (x along the preshear direction, z along its vorticity)
    #[param(inline)]
    pub force_axes: Option<ForceAxesWord>,
    /// The file's encoding when its bytes do not tell: utf-8, utf-16le, utf-16be, windows-1252, latin-1 (default: a byte-order mark, else UTF-8, else Windows-1252 for 8-bit text)
    #[param(inline)]
    pub encoding: Option<EncodingWord>,
    /// Name recorded for a raw-body upload
    #[param(inline)]
    pub file_name: Option<String>,
}

/// The parameters of `GET /api/v1/jobs/{id}/data/{upload_id}/series`.
#[derive(Debug, Deserialize, utoipa::IntoParams)]
#[serde(deny_unknown_fields)]
#[into_params(parameter_in = Query)]
pub struct UploadSeriesParams {
    /// csv (default) or json
    #[param(inline)]
    pub format: Option<FormatWord>,
}

/// The parameters of `GET /api/v1/jobs/{id}/trajectory`.
#[derive(Debug, Deserialize, utoipa::IntoParams)]
#[serde(deny_unknown_fields)]
#[into_params(parameter_in = Query)]
pub struct TrajectoryParams {
    /// One angle of the protocol (default: all); θ experiments only
    #[param(inline)]
    pub theta_deg: Option<Finite>,
    /// One program of the protocol, by index (default: all); program experiments only
    #[param(inline)]
    pub program: Option<Index>,
    /// Sampling interval, s (default: 0.01 strain); the samples of every angle answered count against the response budget
    #[param(inline)]
    pub dt_s: Option<Positive>,
    /// json (default) or csv
    #[param(inline)]
    pub format: Option<FormatWord>,
}

/// `decimal`: a separator, or `auto` (detected).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct DecimalChoice(pub Option<Decimal>);

impl Choice for DecimalChoice {
    const NAMES: &'static [&'static str] = &["auto", "point", "comma"];
    fn choose(word: &str) -> Option<Self> {
        Decimal::parse(word).map(DecimalChoice)
    }
}

impl Choice for ForceAxes {
    const NAMES: &'static [&'static str] = &["flow", "stage"];
    fn choose(word: &str) -> Option<Self> {
        ForceAxes::parse(word)
    }
}

impl Choice for Encoding {
    // Every spelling `Encoding::parse` takes (in any case).
    const NAMES: &'static [&'static str] = &[
        "utf-8",
        "utf8",
        "utf-16le",
        "utf-16-le",
        "utf16le",
        "utf-16be",
        "utf-16-be",
        "utf16be",
        "windows-1252",
        "cp1252",
        "windows1252",
        "latin-1",
        "latin1",
        "iso-8859-1",
    ];
    fn choose(word: &str) -> Option<Self> {
        Encoding::parse(word)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The words the document lists are the words the parsers take.
    #[test]
    fn every_listed_word_is_taken() {
        assert!(
            DecimalChoice::NAMES
                .iter()
                .all(|w| DecimalChoice::choose(w).is_some())
        );
        assert!(
            ForceAxes::NAMES
                .iter()
                .all(|w| ForceAxes::choose(w).is_some())
        );
        assert!(
            Encoding::NAMES
                .iter()
                .all(|w| Encoding::choose(w).is_some())
        );
        assert!(Encoding::choose("utf-7").is_none());
    }
}

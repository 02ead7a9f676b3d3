//! The unit of every time series shearlab produces: one [`Point`] per (θ, strain), whichever
//! physics made it (GW model, DEM, experiment), with its column names and units.

use serde::{Deserialize, Serialize};

/// One output point. Viscosities are in units of the solvent viscosity η0, in the frame of
/// the current shear (flow e1', gradient e2, vorticity e3'); `strain` is counted from the
/// rotation. The fabric is ⟨nn⟩ in the same frame.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Point {
    pub theta_deg: f64,
    /// Position of the point in its job's series (assigned by the engine, increasing).
    pub seq: u64,
    pub strain: f64,
    pub eta12: f64,
    pub eta32: f64,
    pub eta12_h: f64,
    pub eta12_c: f64,
    pub eta32_h: f64,
    pub eta32_c: f64,
    pub xi: f64,
    /// Standard errors of η12 and η32 where the source has them (DEM replicas, experiments);
    /// `None` for the deterministic model.
    pub eta12_err: Option<f64>,
    pub eta32_err: Option<f64>,
    /// Fabric components (11, 22, 33, 12, 13, 23).
    pub fabric: [f64; 6],
    /// Only the totals exist: a rheometer measures η12 and η32 (and their errors), not the
    /// hydrodynamic/contact parts, ξ or the fabric. Those fields are NaN in memory, empty in
    /// CSV, `null` in JSON and NULL in the store. `false` for models and simulations.
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    pub only_totals: bool,
}

/// The leading CSV columns, in this order, for every source.
pub const CORE_COLUMNS: [&str; 9] = [
    "theta_deg",
    "strain",
    "eta12",
    "eta32",
    "eta12_h",
    "eta12_c",
    "eta32_h",
    "eta32_c",
    "xi",
];

/// Uncertainty columns, after the core columns (empty where a source has none).
pub const ERROR_COLUMNS: [&str; 2] = ["eta12_err", "eta32_err"];

/// Fabric columns, after the uncertainty columns.
pub const FABRIC_COLUMNS: [&str; 6] = ["a11", "a22", "a33", "a12", "a13", "a23"];

/// Unit of a column, for exports that carry units.
pub fn unit(column: &str) -> &'static str {
    match column {
        "theta_deg" => "deg",
        c if c.starts_with("eta") => "eta0",
        _ => "1",
    }
}

impl Point {
    /// Every exported value in the order of [`columns`]; `None` where the source has none.
    pub fn values(&self) -> [Option<f64>; 17] {
        // Written out rather than chained: this runs once per number of every CSV and JSON row.
        let measured = |x: f64| (!self.only_totals).then_some(x);
        let f = &self.fabric;
        [
            Some(self.theta_deg),
            Some(self.strain),
            Some(self.eta12),
            Some(self.eta32),
            // eta12_h, eta12_c, eta32_h, eta32_c, xi and the fabric: not measured by a rheometer.
            measured(self.eta12_h),
            measured(self.eta12_c),
            measured(self.eta32_h),
            measured(self.eta32_c),
            measured(self.xi),
            self.eta12_err,
            self.eta32_err,
            measured(f[0]),
            measured(f[1]),
            measured(f[2]),
            measured(f[3]),
            measured(f[4]),
            measured(f[5]),
        ]
    }

    /// Name of the first non-finite value, if any.
    pub fn non_finite_field(&self) -> Option<&'static str> {
        let values = self.values();
        // x − x is 0 for a finite x and NaN otherwise: one sum rather than a branch a value
        // (this runs for every point a model makes).
        #[allow(clippy::eq_op)]
        let probe: f64 = values.iter().map(|v| v.map_or(0.0, |x| x - x)).sum();
        if probe == 0.0 {
            return None;
        }
        columns()
            .zip(values)
            .find(|(_, v)| v.is_some_and(|v| !v.is_finite()))
            .map(|(name, _)| name)
    }
}

/// All exported column names, in order: core, uncertainties, fabric.
pub fn columns() -> impl Iterator<Item = &'static str> {
    CORE_COLUMNS
        .iter()
        .chain(ERROR_COLUMNS.iter())
        .chain(FABRIC_COLUMNS.iter())
        .copied()
}

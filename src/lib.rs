//! shearlab: rheology of dense suspensions under shear rotation.
//!
//! Physics (pure, synchronous): [`job`] (the schema every source shares), [`model`] (the
//! Gillissen–Wilson fabric model), [`analysis`] (features of any series), [`series`] (the
//! point type). [`engine`] runs a job and streams its points; [`output`] writes them;
//! [`bench`] measures speed against accuracy.

pub mod admin;
pub mod analysis;
pub mod angle;
pub mod api;
pub mod archive;
pub mod auth;
pub mod bench;
pub mod dem;
pub mod engine;
pub mod experiment;
pub mod figures;
pub mod job;
pub mod model;
pub mod output;
pub mod provenance;
pub mod queue;
pub mod series;
pub mod server;
pub mod store;

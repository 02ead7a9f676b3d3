//! Particle simulation (DEM) of lubricated frictional spheres under shear rotation, after
//! `../shared/docs/dem-method.md` (the method of Mari, Seto, Morris & Denn 2014, as coded in
//! LF_DEM). Pure and synchronous.
//!
//! Built piece by piece; so far: [`lubrication`], the pair resistance coefficients and the
//! 12×12 pair blocks of the resistance matrix.

pub mod lubrication;

//! Simulations on a cluster: the shared folder's layout ([`layout`]), written by the tasks
//! and read by the server, and the track a task runs ([`track`], `shearlab track`). The
//! server side (submission, polling, ingestion) is `queue::executor::slurm`.

pub mod layout;
pub mod track;

//! Canonical content hash of a job: two specs that ask for the same computation hash alike.

use sha2::{Digest, Sha256};

use super::JobSpec;

/// SHA-256 (hex) of the canonical JSON of the physics of a validated spec: every default
/// filled in, keys sorted, numbers in shortest round-trip form. `label` and `tags` are
/// bookkeeping, not physics, and are left out, so relabelling a job does not change its hash.
pub fn content_hash(spec: &JobSpec) -> String {
    let mut physics = spec.clone();
    physics.label = None;
    physics.tags.clear();
    // How often a simulation saves its state does not change its results.
    if let Some(d) = &mut physics.dem {
        d.checkpoint_every_strain = super::DemParams::default_checkpoint_every_strain();
    }
    // serde_json's default map is a BTreeMap: keys come out sorted.
    let value = serde_json::to_value(&physics).expect("a JobSpec always serialises");
    let canonical = serde_json::to_string(&value).expect("a JSON value always serialises");
    hex::encode(Sha256::digest(canonical.as_bytes()))
}

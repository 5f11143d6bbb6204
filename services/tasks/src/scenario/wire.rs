//! The canonical binary form of a resolved scenario, handed to every participant of a run, and
//! its hash: a participant built from a scenario with another hash refuses to join.

use super::{Scenario, ScenarioError};
use sha2::{Digest, Sha256};

impl Scenario {
    /// SHA-256 of the scenario's canonical binary form: a participant built from a scenario
    /// with another hash refuses to join the run.
    pub fn hash(&self) -> String {
        let bytes = self.to_bytes();
        let digest = Sha256::digest(&bytes);
        digest.iter().map(|b| format!("{b:02x}")).collect()
    }

    /// The canonical binary form handed to every participant: a bincode string holding the
    /// resolved scenario as TOML (the reference's `kind` tag needs a self-describing format;
    /// TOML writes every f64 so that it reads back to the same bits).
    pub fn to_bytes(&self) -> Vec<u8> {
        // a validated scenario holds only finite numbers, strings and tables: both steps succeed
        let text = toml::to_string(self).unwrap_or_default();
        bincode::encode_to_vec(text, bincode::config::standard()).unwrap_or_default()
    }

    pub fn from_bytes(bytes: &[u8]) -> Result<Scenario, ScenarioError> {
        let (text, _): (String, usize) =
            bincode::decode_from_slice(bytes, bincode::config::standard())
                .map_err(|e| ScenarioError::Override(format!("bad scenario blob: {e}")))?;
        toml::from_str(&text)
            .map_err(|e| ScenarioError::Override(format!("bad scenario blob: {e}")))
    }
}

//! A task's resumable state as bytes (bincode): what it publishes after each tick as its
//! snapshot, and what a restarted process continues from.

use crate::error::TaskError;

/// A participant's resumable state as bytes.
pub fn encode<T: serde::Serialize>(state: &T) -> Result<Vec<u8>, TaskError> {
    bincode::serde::encode_to_vec(state, bincode::config::standard())
        .map_err(|e| TaskError::Encode(e.to_string()))
}

/// A participant's resumable state from bytes.
pub fn decode<T: serde::de::DeserializeOwned>(bytes: &[u8]) -> Result<T, TaskError> {
    bincode::serde::decode_from_slice(bytes, bincode::config::standard())
        .map(|(s, _)| s)
        .map_err(|e| TaskError::Decode(e.to_string()))
}

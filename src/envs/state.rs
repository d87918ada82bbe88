//! Saved env states ([`Env::save_state`](super::Env::save_state)): the one binary encoding every env,
//! the vector env and the world use.
//!
//! The encoding is postcard's (serde, little-endian, floats as their exact bits), so a state
//! read back is bit for bit the state written. Decoding checks that every byte was used: a
//! truncated or foreign blob is an error naming what was being read, never a panic.

use serde::Serialize;
use serde::de::DeserializeOwned;

use crate::error::{Error, Result};

/// Serializes `value`.
pub fn encode<T: Serialize + ?Sized>(value: &T) -> Result<Vec<u8>> {
    postcard::to_stdvec(value).map_err(|e| Error::invalid("envs::state::encode", e.to_string()))
}

/// Deserializes a whole `T` from `bytes`; `what` names the state in the error.
pub fn decode<T: DeserializeOwned>(bytes: &[u8], what: &str) -> Result<T> {
    match postcard::take_from_bytes::<T>(bytes) {
        Ok((v, [])) => Ok(v),
        Ok((_, rest)) => Err(Error::invalid(
            "envs::state::decode",
            format!("{what} state: {} bytes left over after {} (a state of another env or version?)", rest.len(), bytes.len() - rest.len()),
        )),
        Err(e) => Err(Error::invalid("envs::state::decode", format!("{what} state ({} bytes) is malformed: {e}", bytes.len()))),
    }
}

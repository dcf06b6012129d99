//! Seed derivation shared by the engine and the libraries: every random stream
//! is named by a label and derived from a base seed, so streams are independent
//! of each other and of the thread count, and stable across platforms.

/// Mixes a base seed and a label into a new 64-bit seed (BLAKE3, stable across platforms).
pub fn derive_seed(base: u64, label: &str) -> u64 {
    let mut h = blake3::Hasher::new();
    h.update(&base.to_le_bytes());
    h.update(label.as_bytes());
    let out = h.finalize();
    u64::from_le_bytes(out.as_bytes()[..8].try_into().expect("8 bytes"))
}

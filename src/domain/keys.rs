//! Ed25519 keys in libsodium's format and the `crypto_sign` "combined" envelope of UFTP (CS1):
//! the 64-byte signature followed by the signed bytes. Private keys are 64 bytes (seed ‖ public
//! key), public keys 32 bytes, both written as base64.

use base64::Engine;
use base64::engine::general_purpose::STANDARD;
use ed25519_dalek::{Signature, Signer, SigningKey, VerifyingKey};

const SIGNATURE_LEN: usize = 64;

#[derive(Debug, thiserror::Error, PartialEq, Eq)]
pub enum KeyError {
    #[error("the key is not base64")]
    NotBase64,
    #[error("a private key is 64 bytes (seed and public key), this one is {0}")]
    PrivateLength(usize),
    #[error("a public key is 32 bytes, this one is {0}")]
    PublicLength(usize),
    #[error("the private key's public half does not belong to its seed")]
    Mismatch,
    #[error("the public key is not a valid Ed25519 point")]
    InvalidPoint,
}

#[derive(Debug, thiserror::Error, PartialEq, Eq)]
pub enum OpenError {
    #[error("the signed body is not base64")]
    NotBase64,
    #[error("the signed body is shorter than a signature")]
    TooShort,
    #[error("the signature does not verify")]
    BadSignature,
}

/// A participant's signing key.
#[derive(Clone)]
pub struct PrivateKey(SigningKey);

impl std::fmt::Debug for PrivateKey {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "PrivateKey(public {})", self.public().to_base64())
    }
}

/// A participant's public key.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct PublicKey(VerifyingKey);

impl PrivateKey {
    /// A new key from the operating system's random source.
    pub fn generate() -> Self {
        let mut seed = [0u8; 32];
        getrandom::fill(&mut seed).expect("the operating system provides randomness");
        PrivateKey(SigningKey::from_bytes(&seed))
    }

    /// Parses a libsodium private key (base64 of seed ‖ public key).
    pub fn from_base64(text: &str) -> Result<Self, KeyError> {
        let bytes = STANDARD
            .decode(text.trim())
            .map_err(|_| KeyError::NotBase64)?;
        let pair: [u8; 64] = bytes
            .as_slice()
            .try_into()
            .map_err(|_| KeyError::PrivateLength(bytes.len()))?;
        SigningKey::from_keypair_bytes(&pair)
            .map(PrivateKey)
            .map_err(|_| KeyError::Mismatch)
    }

    pub fn to_base64(&self) -> String {
        STANDARD.encode(self.0.to_keypair_bytes())
    }

    pub fn public(&self) -> PublicKey {
        PublicKey(self.0.verifying_key())
    }

    /// `crypto_sign`: signature ‖ message.
    pub fn sign(&self, message: &[u8]) -> Vec<u8> {
        let signature = self.0.sign(message);
        let mut out = Vec::with_capacity(SIGNATURE_LEN + message.len());
        out.extend_from_slice(&signature.to_bytes());
        out.extend_from_slice(message);
        out
    }

    /// The base64 `Body` of a SignedMessage carrying `message`.
    pub fn seal(&self, message: &[u8]) -> String {
        STANDARD.encode(self.sign(message))
    }
}

impl PublicKey {
    pub fn from_base64(text: &str) -> Result<Self, KeyError> {
        let bytes = STANDARD
            .decode(text.trim())
            .map_err(|_| KeyError::NotBase64)?;
        let key: [u8; 32] = bytes
            .as_slice()
            .try_into()
            .map_err(|_| KeyError::PublicLength(bytes.len()))?;
        VerifyingKey::from_bytes(&key)
            .map(PublicKey)
            .map_err(|_| KeyError::InvalidPoint)
    }

    pub fn to_base64(&self) -> String {
        STANDARD.encode(self.0.to_bytes())
    }

    /// `crypto_sign_open` of a base64 body: the signed bytes, exactly as they were signed.
    pub fn open(&self, body: &str) -> Result<Vec<u8>, OpenError> {
        let bytes = STANDARD
            .decode(body.trim())
            .map_err(|_| OpenError::NotBase64)?;
        if bytes.len() < SIGNATURE_LEN {
            return Err(OpenError::TooShort);
        }
        let (signature, message) = bytes.split_at(SIGNATURE_LEN);
        let signature = Signature::from_slice(signature).map_err(|_| OpenError::BadSignature)?;
        self.0
            .verify_strict(message, &signature)
            .map_err(|_| OpenError::BadSignature)?;
        Ok(message.to_vec())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sealed_bodies_open_with_the_public_key_only() {
        let key = PrivateKey::generate();
        let body = key.seal(b"<TestMessage/>");
        assert_eq!(key.public().open(&body).unwrap(), b"<TestMessage/>");
        let other = PrivateKey::generate().public();
        assert_eq!(other.open(&body), Err(OpenError::BadSignature));
    }

    #[test]
    fn a_flipped_bit_breaks_the_signature() {
        let key = PrivateKey::generate();
        let mut bytes = key.sign(b"<TestMessage/>");
        let last = bytes.len() - 1;
        bytes[last] ^= 1;
        let body = STANDARD.encode(bytes);
        assert_eq!(key.public().open(&body), Err(OpenError::BadSignature));
    }

    #[test]
    fn keys_round_trip_in_libsodium_format() {
        let key = PrivateKey::generate();
        let text = key.to_base64();
        assert_eq!(STANDARD.decode(&text).unwrap().len(), 64);
        let back = PrivateKey::from_base64(&text).unwrap();
        assert_eq!(back.public(), key.public());
        let public = PublicKey::from_base64(&key.public().to_base64()).unwrap();
        assert_eq!(public, key.public());
    }

    #[test]
    fn malformed_keys_are_refused_with_the_reason() {
        assert_eq!(
            PrivateKey::from_base64("not base64!").unwrap_err(),
            KeyError::NotBase64
        );
        assert_eq!(
            PrivateKey::from_base64(&STANDARD.encode([1u8; 32])).unwrap_err(),
            KeyError::PrivateLength(32)
        );
        let mut pair = PrivateKey::generate().0.to_keypair_bytes();
        pair[40] ^= 0xff;
        assert_eq!(
            PrivateKey::from_base64(&STANDARD.encode(pair)).unwrap_err(),
            KeyError::Mismatch
        );
        assert_eq!(
            PublicKey::from_base64(&STANDARD.encode([1u8; 31])).unwrap_err(),
            KeyError::PublicLength(31)
        );
    }
}

//! The part of Rerun's SDK that eusbsp uses, under the paths of Rerun's
//! umbrella crate `rerun` (`rerun::Scalars`, `rerun::RecordingStream`,
//! `rerun::blueprint`, `rerun::external::re_log_encoding`), so that the code
//! reads as Rerun's documentation does.
//!
//! The umbrella crate depends, whatever its features, on the remote-catalogue
//! client (`re_redap_client`, `re_auth` and through them TLS with `aws-lc-sys`
//! and `ring`) and on the viewer's chunk store and entity database; eusbsp
//! needs none of them to write recordings, stream them to a viewer or read
//! them back. Depending on `re_sdk`, `re_sdk_types` and `re_log_encoding`
//! directly leaves them out of the build (docs/design.md#build).

pub use re_sdk::*;
pub use re_sdk_types::archetypes::*;
pub use re_sdk_types::components::Color;

/// Crates the SDK is built on, as the umbrella crate re-exports them.
pub mod external {
    pub use re_log_encoding;
}

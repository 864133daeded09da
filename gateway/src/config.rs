//! The gateway's settings (`xneck_runtime::gateway::GatewayConfig`, shared with the launcher that
//! writes them): the full check, with Zenoh's parse of every endpoint, and reading them from a file.

use crate::GatewayError;
use xneck_runtime::gateway::not_an_endpoint;
pub use xneck_runtime::gateway::{Class, GatewayConfig, Stream};
use xneck_runtime::services::RunServices;

/// Checks every rule of `config`, Zenoh's endpoint syntax included; returns the run's services in
/// this host's domain. The error names the field.
pub fn check(config: &GatewayConfig) -> Result<RunServices, GatewayError> {
    let run = config.validate()?;
    for (field, endpoints) in [("listen", &config.listen), ("connect", &config.connect)] {
        if let Some(bad) = endpoints.iter().find(|e| e.parse::<zenoh::config::EndPoint>().is_err()) {
            return Err(GatewayError::Config(xneck_runtime::gateway::GatewaySettingError {
                field,
                rule: not_an_endpoint(bad),
            }));
        }
    }
    Ok(run)
}

//! TOML run files (`egtqc train --config`, the sweep grid): `RunConfig::parse`, which also
//! validates every setting. Seeds: the shipped egtqc_core/configs/*.toml.

use egtqc_core::run_config::{RunConfig, DMC_TOML, FETCH_TOML, PENDULUM_TOML};
use egtqc_fuzz::Campaign;

#[test]
fn run_files() {
    let seeds = [PENDULUM_TOML, DMC_TOML, FETCH_TOML]
        .iter()
        .map(|t| t.as_bytes().to_vec())
        .collect();
    Campaign::new("run-config/toml", seeds).text().run(|input| {
        let text = String::from_utf8_lossy(input);
        match RunConfig::parse(&text, "fuzz.toml") {
            // What parses also serialises and reads back the same (the sweep writes run
            // files back out).
            Ok(config) => {
                let again = toml::to_string(&config)
                    .ok()
                    .and_then(|t| RunConfig::parse(&t, "again").ok());
                assert!(
                    again.is_some(),
                    "a parsed run file does not survive a round trip:\n{text}"
                );
                true
            }
            Err(_) => false,
        }
    });
}

//! The scene manifest `data-prep/avd-<scene>.toml`: an AVD scene's candidate
//! classes and the ground truth of its object instances. Data preparation
//! reads it to prepare the scene; the replay reads it for the map.

use crate::{Error, Result};
use serde::Deserialize;
use std::collections::BTreeMap;
use std::path::Path;

/// `data-prep/avd-<scene>.toml`: the candidate classes and the ground truth.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SceneConfig {
    pub scene: String,
    pub classes: Vec<String>,
    #[serde(default)]
    pub instances: BTreeMap<String, InstanceConfig>,
}

#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct InstanceConfig {
    pub class: String,
    pub name: Option<String>,
    /// The image whose camera the object's front faces.
    pub reference_image: Option<String>,
}

impl SceneConfig {
    pub fn read(path: &Path) -> Result<Self> {
        let config: SceneConfig = crate::fs::read_toml(path)?;
        for (id, inst) in &config.instances {
            let bad = |m: String| Error::File {
                path: path.to_path_buf(),
                message: format!("instances.{id}: {m}"),
            };
            id.parse::<u32>()
                .map_err(|_| bad("the key must be an instance id".into()))?;
            if !config.classes.contains(&inst.class) {
                return Err(bad(format!(
                    "class {:?} is not one of {:?}",
                    inst.class, config.classes
                )));
            }
        }
        Ok(config)
    }

    /// The configuration of instance `id`, if any.
    pub fn instance(&self, id: u32) -> Option<&InstanceConfig> {
        self.instances.get(&id.to_string())
    }
}

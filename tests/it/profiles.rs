//! The build settings that docs/design.md#build designs: the crates built
//! optimised are the same in the tests' and the release profile, each is a
//! crate the build has, and CI's Clippy wrapper fails the build on a lint.

use crate::common;
use common::{repo, TestResult};
use std::collections::BTreeSet;
use std::process::Command;

/// The crates of `[profile.NAME.package.*]` that set an opt-level, and the
/// level of the `"*"` entry.
fn optimised(manifest: &toml::Table, profile: &str) -> Result<(BTreeSet<String>, i64), String> {
    let packages = manifest
        .get("profile")
        .and_then(|p| p.get(profile))
        .and_then(|p| p.get("package"))
        .and_then(|p| p.as_table())
        .ok_or(format!("no [profile.{profile}.package]"))?;
    let level = |name: &str| {
        packages
            .get(name)
            .and_then(|t| t.get("opt-level"))
            .and_then(|l| l.as_integer())
    };
    let all = level("*").ok_or(format!("no opt-level in [profile.{profile}.package.\"*\"]"))?;
    let hot = packages
        .keys()
        .filter(|k| *k != "*" && level(k).is_some_and(|l| l > all))
        .cloned()
        .collect();
    Ok((hot, all))
}

#[test]
fn tests_and_release_optimise_the_same_dependencies() -> TestResult {
    let manifest: toml::Table = std::fs::read_to_string(repo("Cargo.toml"))?.parse()?;
    let (dev, dev_all) = optimised(&manifest, "dev")?;
    let (release, release_all) = optimised(&manifest, "release")?;
    assert_eq!(
        dev_all, 0,
        "dependencies build at opt-level 0 in dev and tests"
    );
    assert_eq!(
        release_all, 0,
        "dependencies build at opt-level 0 in release"
    );
    assert_eq!(dev, release, "the hot lists of dev and release differ");
    assert!(dev.len() >= 10, "{dev:?}");
    // Each is a crate of the build (a stale name would silently set nothing).
    let lock = std::fs::read_to_string(repo("Cargo.lock"))?;
    for name in &dev {
        assert!(
            lock.contains(&format!("name = \"{name}\"\n")),
            "{name} is optimised but not in Cargo.lock"
        );
    }
    Ok(())
}

/// A scratch crate with a Clippy lint (`&Vec<i32>`, `ptr_arg`), built with
/// cargo through `scripts/clippy-wrapper` as `.ci/run` builds: it fails and
/// names the lint; without the wrapper it builds.
#[test]
fn the_clippy_wrapper_fails_the_build_on_a_lint() -> TestResult {
    let dir = tempfile::tempdir()?;
    std::fs::write(
        dir.path().join("Cargo.toml"),
        "[package]\nname = \"lint-probe\"\nversion = \"0.1.0\"\nedition = \"2021\"\n\n[workspace]\n",
    )?;
    std::fs::create_dir(dir.path().join("src"))?;
    std::fs::write(
        dir.path().join("src/lib.rs"),
        "pub fn count(v: &Vec<i32>) -> usize {\n    v.len()\n}\n",
    )?;
    let build = |wrapper: bool| -> Result<(bool, String), Box<dyn std::error::Error>> {
        let mut cmd = Command::new(std::env::var("CARGO").unwrap_or_else(|_| "cargo".into()));
        cmd.args(["build", "--offline", "--quiet"])
            .current_dir(dir.path())
            .env("CARGO_TARGET_DIR", dir.path().join("target"))
            .env_remove("RUSTC_WORKSPACE_WRAPPER")
            .env_remove("RUSTC_WRAPPER");
        if wrapper {
            cmd.env("RUSTC_WORKSPACE_WRAPPER", repo("scripts/clippy-wrapper"));
        }
        let out = cmd.output()?;
        Ok((
            out.status.success(),
            String::from_utf8_lossy(&out.stderr).into_owned(),
        ))
    };
    let (ok, text) = build(true)?;
    assert!(!ok, "the lint passed:\n{text}");
    assert!(
        text.contains("ptr_arg") || text.contains("ptr-arg"),
        "{text}"
    );
    let (ok, text) = build(false)?;
    assert!(ok, "{text}");
    Ok(())
}

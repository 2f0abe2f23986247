//! `scripts/check-dependencies`, the guard against crates nobody meant
//! (docs/design.md#build): it passes the committed list, and refuses a list
//! that misses a crate the build has, names one it no longer has, or forbids
//! one it builds.

use crate::common;
use common::{repo, TestResult};
use std::process::Command;

/// Runs the guard against `list` (the committed list, edited): whether it
/// passed, and what it printed.
fn check(edit: impl Fn(String) -> String) -> Result<(bool, String), Box<dyn std::error::Error>> {
    let dir = tempfile::tempdir()?;
    let list = dir.path().join("allowed-crates.txt");
    std::fs::write(
        &list,
        edit(std::fs::read_to_string(repo("scripts/allowed-crates.txt"))?),
    )?;
    let out = Command::new("python3")
        .arg(repo("scripts/check-dependencies"))
        .arg("--list")
        .arg(&list)
        .output()?;
    let text =
        String::from_utf8_lossy(&out.stdout).into_owned() + &String::from_utf8_lossy(&out.stderr);
    Ok((out.status.success(), text))
}

#[test]
fn the_committed_list_is_the_build() -> TestResult {
    let (ok, text) = check(|list| list)?;
    assert!(ok, "{text}");
    Ok(())
}

/// The guard refuses the edited list, printing each of `expected`.
fn refused(edit: impl Fn(String) -> String, expected: &[&str]) -> TestResult {
    let (ok, text) = check(edit)?;
    assert!(!ok, "the guard passed:\n{text}");
    for e in expected {
        assert!(text.contains(e), "expected {e:?} in:\n{text}");
    }
    Ok(())
}

#[test]
fn a_crate_the_list_does_not_name_is_refused() -> TestResult {
    refused(
        |list| list.replace("\nzenoh-link-tcp\n", "\n"),
        &["gained 1 crate", "zenoh-link-tcp v"],
    )
}

#[test]
fn a_crate_no_longer_built_is_refused() -> TestResult {
    refused(
        |list| list + "aws-lc-sys-not-a-crate\n",
        &["no longer has", "aws-lc-sys-not-a-crate"],
    )
}

#[test]
fn a_forbidden_crate_is_refused_with_its_reason() -> TestResult {
    refused(
        |list| list.replace("\nzenoh-link-tcp\n", "\n!zenoh-link-tcp  no TCP today\n"),
        &["zenoh-link-tcp is built, and must not be: no TCP today"],
    )
}

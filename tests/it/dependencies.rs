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

#[test]
fn a_crate_the_list_does_not_name_is_refused() -> TestResult {
    let (ok, text) = check(|list| list.replace("\nzenoh-link-tcp\n", "\n"))?;
    assert!(
        !ok && text.contains("gained 1 crate") && text.contains("zenoh-link-tcp v"),
        "{text}"
    );
    Ok(())
}

#[test]
fn a_crate_no_longer_built_is_refused() -> TestResult {
    let (ok, text) = check(|list| list + "aws-lc-sys-not-a-crate\n")?;
    assert!(
        !ok && text.contains("no longer has") && text.contains("aws-lc-sys-not-a-crate"),
        "{text}"
    );
    Ok(())
}

#[test]
fn a_forbidden_crate_is_refused_with_its_reason() -> TestResult {
    let (ok, text) =
        check(|list| list.replace("\nzenoh-link-tcp\n", "\n!zenoh-link-tcp  no TCP today\n"))?;
    assert!(
        !ok && text.contains("zenoh-link-tcp is built, and must not be: no TCP today"),
        "{text}"
    );
    Ok(())
}

//! Progress bars on stderr, in one style: long work shows how far it is.

use crate::{Error, Result};

/// A bar over `total` `unit`s (hidden unless `shown`), with a message beside it.
pub fn counted(shown: bool, total: usize, unit: &str) -> Result<indicatif::ProgressBar> {
    let bar = if shown {
        indicatif::ProgressBar::new(total as u64)
    } else {
        indicatif::ProgressBar::hidden()
    };
    bar.set_style(
        indicatif::ProgressStyle::with_template(&format!(
            "{{bar:40}} {{pos}}/{{len}} {unit}  {{msg}}  [{{elapsed}}<{{eta}}]"
        ))
        .map_err(|e| Error::invalid("progress bar", e.to_string()))?,
    );
    Ok(bar)
}

/// A bar for work counted in items (images, crops) whose number the work
/// sets, labelled `message`.
pub fn items(message: &'static str) -> indicatif::ProgressBar {
    let bar = indicatif::ProgressBar::new(0);
    if let Ok(style) =
        indicatif::ProgressStyle::with_template("{msg} {bar:40} {pos}/{len} [{elapsed}, eta {eta}]")
    {
        bar.set_style(style);
    }
    bar.set_message(message);
    bar
}

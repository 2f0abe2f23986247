//! Layer 4 (after `models`), the file formats: the measurement log, the
//! posterior log, scene files, reading `.rrd` recordings back, and `inspect`.
//! May use `math` and `models` (a log's header names its classifier model);
//! used by `beliefs` and every layer above.

pub mod classifications;
pub mod inspect;
pub mod measurement_log;
pub mod posterior_log;
pub mod rrd;
pub mod scene_config;
pub mod scene_file;

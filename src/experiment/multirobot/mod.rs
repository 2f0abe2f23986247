//! Multi-robot studies (Ch. 4, docs/design.md#multi-robot): several robots
//! with local, distributed and double-counting beliefs side by side, in one
//! process or as processes over Zenoh, on the simulated scenario of
//! Sec. 4.3 or the real scene.

pub mod config;
mod plots;
pub mod results;
mod run;

pub use config::{MultiRobotExperiment, MultiRobotStudyConfig, MultiRobotWorld};
pub use results::StepRow;
pub use run::{
    multirobot_table, read_rows, robot_files, run_in_process, run_key, run_robot,
    run_robot_over_zenoh, team, team_step, write_robot_output, MultiRobotReport, MultiRobotRun,
    RobotOutput, RobotRequest,
};

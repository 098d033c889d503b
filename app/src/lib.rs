//! DexDiff Studio: the jobs shared by the headless CLI and the GUI, and the GUI itself.
//! The `studio` binary (src/main.rs) is the command line over these.

pub mod dispatch;
pub mod gui;
pub mod jobs;
pub mod record;

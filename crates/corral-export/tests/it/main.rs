//! Export round trips: a dataset written with `DatasetWriter` is exported to LeRobot v3.0 and
//! robomimic, then read back with independent readers (the `parquet` crate's arrow reader and
//! libhdf5) and compared value by value with the source episodes. Bad input must fail with an
//! error that names the problem and leave no output behind.

// Test helpers outside #[test] functions unwrap too: a failure there is a failed test.
#![allow(clippy::unwrap_used)]

mod errors;
mod fixtures;
mod lerobot;
mod robomimic;

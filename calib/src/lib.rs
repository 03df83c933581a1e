//! # pendulum-calib
#![deny(missing_docs)]

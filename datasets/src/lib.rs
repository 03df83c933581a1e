//! # pendulum-datasets
#![deny(missing_docs)]

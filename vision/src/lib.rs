//! # pendulum-vision
#![deny(missing_docs)]

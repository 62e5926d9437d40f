//! htm

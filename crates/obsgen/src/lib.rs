//! obsgen

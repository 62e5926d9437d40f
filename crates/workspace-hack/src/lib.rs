//! The workspace's feature unification, managed by `cargo hakari`: this crate
//! has no code, only dependencies with the union of the features that the
//! workspace's builds enable on them (`Cargo.toml`, generated). The crates
//! that are built on their own (`supportive-cli`, the Python extension, `xtask`
//! and the workspace tests) depend on it, so that `cargo xtask experiment`,
//! `cargo test --workspace` and maturin's build of the extension resolve every
//! dependency with the same features and compile it once. The library crates
//! do not (they stay free of it for the projects that depend on them).
//! After changing a dependency: `cargo hakari generate` (docs/ARCHITECTURE.md).

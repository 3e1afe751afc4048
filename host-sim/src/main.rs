//! `civs` command.
fn main() {}

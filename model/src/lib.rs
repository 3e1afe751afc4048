//! The DQN model tooling.

//! The paper's DQN decision through the firmware itself (being wired: waits for
//! `civs_firmware::policy`).

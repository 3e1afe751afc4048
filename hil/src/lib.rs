//! The OBU as a device.

//! crc (being written).

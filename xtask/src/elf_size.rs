//! Flash and static RAM of the image, read from its ELF section headers.
//!
//! Allocated sections only: a `NOBITS` section (`.bss`, `.uninit`) takes RAM; a writable
//! `PROGBITS` section (`.data`) takes RAM and its initial image takes flash; every other allocated
//! section (`.vector_table`, `.text`, `.rodata`) takes flash. Debug sections are not allocated.

use std::path::Path;

use anyhow::{Context, Result};
use object::elf::{SHF_ALLOC, SHF_WRITE, SHT_NOBITS};
use object::read::elf::{ElfFile32, FileHeader, SectionHeader};
use object::Endianness;

/// Bytes of flash and static RAM.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Footprint {
    /// `.vector_table` + `.text` + `.rodata` (+ the load image of `.data`).
    pub flash: u64,
    /// `.data` + `.bss` + `.uninit`.
    pub ram: u64,
}

/// Footprint of the ELF at `path`.
pub fn footprint(path: &Path) -> Result<Footprint> {
    let bytes = std::fs::read(path).with_context(|| format!("cannot read {}", path.display()))?;
    let elf = ElfFile32::<Endianness>::parse(bytes.as_slice())
        .with_context(|| format!("{} is not a 32-bit ELF file", path.display()))?;
    let endian = elf.endian();
    let sections = elf
        .elf_header()
        .sections(endian, bytes.as_slice())
        .with_context(|| format!("cannot read the section headers of {}", path.display()))?;
    let mut footprint = Footprint { flash: 0, ram: 0 };
    for section in sections.iter() {
        let flags = section.sh_flags(endian);
        if flags & SHF_ALLOC == 0 {
            continue;
        }
        let size = u64::from(section.sh_size(endian));
        if section.sh_type(endian) == SHT_NOBITS {
            footprint.ram += size;
        } else if flags & SHF_WRITE != 0 {
            footprint.ram += size;
            footprint.flash += size;
        } else {
            footprint.flash += size;
        }
    }
    Ok(footprint)
}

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

#[cfg(test)]
mod tests {
    use super::*;
    use object::elf::{SHF_EXECINSTR, SHT_PROGBITS, SHT_STRTAB};

    /// A little-endian ELF32 with only a section table: `(name, type, flags, size)` per section.
    fn elf32(sections: &[(&str, u32, u32, u32)]) -> Vec<u8> {
        let mut names = vec![0u8];
        let mut name_at = Vec::new();
        for (name, ..) in sections.iter().chain([&(".shstrtab", 0, 0, 0)]) {
            name_at.push(names.len() as u32);
            names.extend_from_slice(name.as_bytes());
            names.push(0);
        }
        let count = sections.len() + 2; // the null section, the sections, .shstrtab
        let strtab_offset = 52 + 40 * count as u32;
        let mut elf = vec![0x7f, b'E', b'L', b'F', 1, 1, 1, 0, 0, 0, 0, 0, 0, 0, 0, 0];
        let u16s = |v: &mut Vec<u8>, xs: &[u16]| xs.iter().for_each(|x| v.extend(x.to_le_bytes()));
        let u32s = |v: &mut Vec<u8>, xs: &[u32]| xs.iter().for_each(|x| v.extend(x.to_le_bytes()));
        u16s(&mut elf, &[2, 40]); // executable, ARM
        u32s(&mut elf, &[1, 0, 0, 52, 0]); // version, entry, phoff, shoff, flags
        u16s(&mut elf, &[52, 32, 0, 40, count as u16, count as u16 - 1]);
        elf.extend([0u8; 40]);
        for (i, &(_, kind, flags, size)) in sections.iter().enumerate() {
            u32s(&mut elf, &[name_at[i], kind, flags, 0, 0, size, 0, 0, 4, 0]);
        }
        let strtab = [name_at[sections.len()], SHT_STRTAB, 0, 0, strtab_offset];
        u32s(&mut elf, &strtab);
        u32s(&mut elf, &[names.len() as u32, 0, 0, 1, 0]);
        elf.extend(names);
        elf
    }

    #[test]
    fn flash_and_ram_are_summed_by_section_kind() {
        let (a, w, x) = (SHF_ALLOC, SHF_WRITE, SHF_EXECINSTR);
        let bytes = elf32(&[
            (".vector_table", SHT_PROGBITS, a, 1024),
            (".text", SHT_PROGBITS, a | x, 8000),
            (".rodata", SHT_PROGBITS, a, 500),
            (".data", SHT_PROGBITS, a | w, 16),
            (".bss", SHT_NOBITS, a | w, 4000),
            (".uninit", SHT_NOBITS, a | w, 100),
            (".debug_info", SHT_PROGBITS, 0, 99_999),
        ]);
        let path = std::env::temp_dir().join(format!("xtask-elf-test-{}", std::process::id()));
        std::fs::write(&path, bytes).unwrap();
        // flash = 1024 + 8000 + 500 + 16 (the load image of .data); RAM = 16 + 4000 + 100.
        assert_eq!(
            footprint(&path).unwrap(),
            Footprint {
                flash: 9540,
                ram: 4116
            }
        );
        std::fs::remove_file(&path).unwrap();
    }

    #[test]
    fn a_file_that_is_not_elf32_is_an_error_naming_it() {
        let path = std::env::temp_dir().join(format!("xtask-not-elf-{}", std::process::id()));
        std::fs::write(&path, b"not an elf").unwrap();
        let err = footprint(&path).unwrap_err().to_string();
        assert!(err.contains("is not a 32-bit ELF"), "{err}");
        std::fs::remove_file(&path).unwrap();
    }
}

//! Flash and RAM use of a linked image, from its ELF program headers.
//!
//! Flash is every loadable byte whose load address lies in the chip's flash (code, read-only
//! data, the initial values of `.data`, the header). RAM is the memory size of every loadable
//! segment whose run-time address lies in RAM (`.data`, `.bss`, `.uninit`); the stack is the
//! rest of RAM (cortex-m-rt places it at the top).

use vlca_image::elf::{self, ElfError};
use vlca_image::{ChipId, MemoryMap};

/// The memory map each board's `memory.x` uses: [`ChipId::memory_map`], the one source.
pub fn memory_map(chip: ChipId) -> MemoryMap {
    chip.memory_map()
}

/// Measured use of one image.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct ImageSize {
    /// Bytes of flash.
    pub flash_bytes: u64,
    /// Bytes of static RAM.
    pub ram_bytes: u64,
}

impl ImageSize {
    /// True when both fit the map.
    pub fn fits(&self, map: &MemoryMap) -> bool {
        self.flash_bytes <= map.flash_len as u64 && self.ram_bytes <= map.ram_len as u64
    }
}

/// Measures an ELF image against a memory map.
pub fn measure(elf_bytes: &[u8], map: &MemoryMap) -> Result<ImageSize, ElfError> {
    // Count everything in a 16 MiB window above each origin, so that an image larger than the
    // region (were the linker ever told a wrong length) is counted whole and then refused.
    const WINDOW: u64 = 16 << 20;
    let in_range = |addr: u32, origin: u32, _len: u32| {
        addr >= origin && (addr as u64) < origin as u64 + WINDOW
    };
    let mut flash = 0u64;
    let mut ram = 0u64;
    for s in elf::all_load_segments(elf_bytes)? {
        if s.filesz > 0 && in_range(s.paddr, map.flash_origin, map.flash_len) {
            flash += s.filesz as u64;
        }
        if in_range(s.vaddr, map.ram_origin, map.ram_len) {
            ram += s.memsz as u64;
        }
    }
    Ok(ImageSize {
        flash_bytes: flash,
        ram_bytes: ram,
    })
}

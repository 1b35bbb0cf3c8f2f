//! Every board's `memory.x` agrees with [`ChipId::memory_map`], the one memory map of the tree,
//! and places the image header where [`HEADER_OFFSET`] says.
use std::path::{Path, PathBuf};
use vlca_image::{ChipId, MemoryMap, HEADER_LEN, HEADER_OFFSET};

/// The chip of each board crate under `firmware/boards/` (as `build-all.sh` names them).
const BOARDS: [(&str, ChipId); 3] = [
    ("b-g431b-esc1", ChipId::Stm32g431cb),
    ("stm32g474", ChipId::Stm32g474re),
    ("qemu", ChipId::Mps2An386),
];

fn boards_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../boards")
}

/// `0x08000000` or `128K` / `1M` / a decimal number.
fn number(s: &str) -> u32 {
    let s = s.trim();
    if let Some(hex) = s.strip_prefix("0x").or_else(|| s.strip_prefix("0X")) {
        return u32::from_str_radix(hex, 16).unwrap_or_else(|e| panic!("{s}: {e}"));
    }
    let (digits, scale) = match s.as_bytes().last() {
        Some(b'K' | b'k') => (&s[..s.len() - 1], 1024),
        Some(b'M' | b'm') => (&s[..s.len() - 1], 1024 * 1024),
        _ => (s, 1),
    };
    digits.parse::<u32>().unwrap_or_else(|e| panic!("{s}: {e}")) * scale
}

/// `(origin, length)` of the `MEMORY` region `name` (`FLASH : ORIGIN = .., LENGTH = ..`).
fn region(text: &str, name: &str) -> (u32, u32) {
    let line = text
        .lines()
        .map(str::trim)
        .find(|l| {
            l.split(':')
                .next()
                .is_some_and(|head| head.trim() == name && l.contains("ORIGIN"))
        })
        .unwrap_or_else(|| panic!("no {name} region"));
    let field = |key: &str| {
        let rest =
            &line[line.find(key).unwrap_or_else(|| panic!("{line}: no {key}")) + key.len()..];
        let rest = rest.trim_start().trim_start_matches('=');
        number(rest.split(',').next().unwrap_or(rest))
    };
    (field("ORIGIN"), field("LENGTH"))
}

/// The value of `ORIGIN(FLASH) + <offset>` in the line that contains `marker`.
fn flash_offset(text: &str, marker: &str) -> usize {
    let line = text
        .lines()
        .find(|l| l.contains(marker) && l.contains("ORIGIN(FLASH) +"))
        .unwrap_or_else(|| panic!("no `{marker}` at ORIGIN(FLASH) + offset"));
    let rest = &line[line.find("ORIGIN(FLASH) +").unwrap_or(0) + "ORIGIN(FLASH) +".len()..];
    let token = rest
        .split(|c: char| c.is_whitespace() || c == ';' || c == ':')
        .find(|t| !t.is_empty())
        .unwrap_or_default();
    number(token) as usize
}

#[test]
fn every_memory_x_matches_the_memory_map() {
    for (board, chip) in BOARDS {
        let path = boards_dir().join(board).join("memory.x");
        let text =
            std::fs::read_to_string(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
        let map = chip.memory_map();
        let (flash_origin, flash_len) = region(&text, "FLASH");
        let (ram_origin, ram_len) = region(&text, "RAM");
        assert_eq!(
            MemoryMap {
                flash_origin,
                flash_len,
                ram_origin,
                ram_len,
                fill: map.fill,
            },
            map,
            "{board}/memory.x against ChipId::{chip:?}.memory_map()"
        );
        assert_eq!(
            flash_offset(&text, ".image_header"),
            HEADER_OFFSET,
            "{board}: header section"
        );
        assert_eq!(
            flash_offset(&text, "_stext"),
            HEADER_OFFSET + HEADER_LEN,
            "{board}: code starts after the header"
        );
    }
}

#[test]
fn every_board_with_a_memory_x_is_listed() {
    let mut found: Vec<String> = std::fs::read_dir(boards_dir())
        .expect("firmware/boards")
        .filter_map(Result::ok)
        .filter(|e| e.path().join("memory.x").is_file())
        .map(|e| e.file_name().to_string_lossy().into_owned())
        .collect();
    found.sort();
    let mut listed: Vec<String> = BOARDS.iter().map(|(b, _)| b.to_string()).collect();
    listed.sort();
    assert_eq!(found, listed, "add the new board and its chip to BOARDS");
}

#[test]
fn the_parser_reads_what_it_checks() {
    let text = "MEMORY\n{\n  FLASH : ORIGIN = 0x08000000, LENGTH = 128K\n  RAM : ORIGIN = 0x20000000, LENGTH = 1M\n}\n_stext = ORIGIN(FLASH) + 0x440;\n  .image_header ORIGIN(FLASH) + 0x400 :\n";
    assert_eq!(region(text, "FLASH"), (0x0800_0000, 128 * 1024));
    assert_eq!(region(text, "RAM"), (0x2000_0000, 1024 * 1024));
    assert_eq!(flash_offset(text, "_stext"), 0x440);
    assert_eq!(flash_offset(text, ".image_header"), 0x400);
}

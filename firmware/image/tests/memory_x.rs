//! Every board's `memory.x` agrees with [`ChipId::memory_map`], the one memory map of the tree,
//! and places the image header where [`HEADER_OFFSET`] says; every bootloader crate's
//! `memory.x` and the application's agree with [`ChipId::partitions`], which meets
//! embassy-boot's rules; and the QEMU update demo's two `memory.x` agree with its partition map
//! (`firmware/boards/qemu-partitions.rs`).
use std::path::{Path, PathBuf};
use vlca_image::{ChipId, MemoryMap, Partitions, Region, HEADER_LEN, HEADER_OFFSET};

/// The chip of each board crate under `firmware/boards/` (as `build-all.sh` names them).
const BOARDS: [(&str, ChipId); 3] = [
    ("b-g431b-esc1", ChipId::Stm32g431cb),
    ("stm32g474", ChipId::Stm32g474re),
    ("qemu", ChipId::Mps2An386),
];

/// The bootloader crates (`firmware/boards/<board>-boot`) and their chips.
const BOOTLOADERS: [(&str, ChipId); 2] = [
    ("b-g431b-esc1-boot", ChipId::Stm32g431cb),
    ("stm32g474-boot", ChipId::Stm32g474re),
];

/// The crates of the QEMU update demo (docs/flashing.md, "The QEMU demo"): its bootloader and
/// its image linked for ACTIVE, both on the demo's own map over SSRAM1 rather than a chip's
/// [`ChipId::partitions`] (QEMU has none: its default image runs without a bootloader).
const QEMU_DEMO: [&str; 2] = ["qemu-bootloader", "qemu-update"];

#[allow(dead_code)]
#[path = "../../boards/qemu-partitions.rs"]
mod qemu_partitions;

/// Where the bootloader puts the update public key, from the BOOTLOADER origin.
const UPDATE_KEY_OFFSET: u32 = 0x400;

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

/// The four partitions as a `memory.x` writes them.
fn partitions_of(text: &str) -> [Region; 4] {
    ["BOOTLOADER", "BOOTLOADER_STATE", "ACTIVE", "DFU"].map(|name| {
        let (origin, len) = region(text, name);
        Region { origin, len }
    })
}

fn read(crate_dir: &str) -> String {
    let path = boards_dir().join(crate_dir).join("memory.x");
    std::fs::read_to_string(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()))
}

#[test]
fn every_partition_map_meets_embassy_boots_rules() {
    for chip in ChipId::ALL {
        let Some(p) = chip.partitions() else { continue };
        assert!(p.check(chip.chip_flash()), "{chip}: {p:?}");
        // The update key and the code after it fit the bootloader's first page.
        assert!(UPDATE_KEY_OFFSET + 32 <= p.page, "{chip}");
    }
}

#[test]
fn the_partition_check_refuses_what_embassy_boot_refuses() {
    let good = ChipId::Stm32g474re.partitions().expect("G474 partitions");
    let flash = ChipId::Stm32g474re.chip_flash();
    assert!(good.check(flash));
    let dfu_too_small = Partitions {
        dfu: Region {
            len: good.active.len,
            ..good.dfu
        },
        ..good
    };
    assert!(
        !dfu_too_small.check(flash),
        "DFU must be a page larger than ACTIVE"
    );
    let overlap = Partitions {
        active: Region {
            origin: good.active.origin - good.page,
            ..good.active
        },
        ..good
    };
    assert!(!overlap.check(flash), "partitions must not overlap");
    let across_banks = Partitions {
        active: Region {
            len: good.active.len + good.page,
            ..good.active
        },
        ..good
    };
    assert!(
        !across_banks.check(flash),
        "no partition across a bank boundary"
    );
    // On the dual-bank G474 the application must not write the bank it runs from.
    let state_beside_code = Partitions {
        state: Region {
            origin: good.active.origin,
            len: good.state.len,
        },
        active: Region {
            origin: good.active.origin + good.state.len,
            len: good.active.len - good.state.len,
        },
        ..good
    };
    assert!(!state_beside_code.writes_beside_active());
    assert!(
        !state_beside_code.check(flash),
        "state and DFU outside ACTIVE's bank"
    );
    assert!(good.writes_beside_active());
    // A single-bank chip has no other bank: the rule does not apply there.
    let g431 = ChipId::Stm32g431cb.partitions().expect("G431 partitions");
    assert!(!g431.writes_beside_active());
    assert!(g431.check(ChipId::Stm32g431cb.chip_flash()));
    let unaligned = Partitions {
        bootloader: Region {
            len: good.bootloader.len + 8,
            ..good.bootloader
        },
        ..good
    };
    assert!(!unaligned.check(flash), "page-aligned");
    let overflow = Partitions {
        dfu: Region {
            len: flash.end() - good.dfu.origin + good.page,
            ..good.dfu
        },
        ..good
    };
    assert!(!overflow.check(flash), "inside the chip's flash");
    let state_short = Partitions {
        state: Region {
            len: 0,
            ..good.state
        },
        ..good
    };
    assert!(
        !state_short.check(flash),
        "state too small for the swap progress"
    );
}

#[test]
fn bootloader_memory_x_matches_the_partitions() {
    for (krate, chip) in BOOTLOADERS {
        let text = read(krate);
        let p = chip
            .partitions()
            .expect("a chip with a bootloader crate has partitions");
        assert_eq!(partitions_of(&text), p.regions(), "{krate}/memory.x");
        let (origin, len) = region(&text, "FLASH");
        assert_eq!(
            Region { origin, len },
            p.bootloader,
            "{krate}: FLASH is BOOTLOADER"
        );
        assert_eq!(
            flash_offset(&text, ".update_key") as u32,
            UPDATE_KEY_OFFSET,
            "{krate}"
        );
        assert_eq!(
            flash_offset(&text, "_stext") as u32,
            UPDATE_KEY_OFFSET + 32,
            "{krate}"
        );
    }
}

#[test]
fn an_application_linked_for_active_has_the_bootloaders_map() {
    let mut linked_for_active = 0;
    for (board, chip) in BOARDS {
        if !chip.boots_from_active() {
            continue;
        }
        linked_for_active += 1;
        let text = read(board);
        let p = chip.partitions().expect("partitions");
        assert_eq!(partitions_of(&text), p.regions(), "{board}/memory.x");
        assert_eq!(chip.memory_map().flash_origin, p.active.origin, "{board}");
        assert_eq!(chip.memory_map().flash_len, p.active.len, "{board}");
        let key = text
            .lines()
            .find(|l| l.trim_start().starts_with("__vlca_update_key"))
            .unwrap_or_else(|| panic!("{board}: no __vlca_update_key"));
        assert!(
            key.contains(&format!("ORIGIN(BOOTLOADER) + {UPDATE_KEY_OFFSET:#x}")),
            "{board}: {key}"
        );
    }
    // The G474 runs behind its bootloader (the G431's image does not fit ACTIVE yet).
    assert!(ChipId::Stm32g474re.boots_from_active());
    assert!(linked_for_active >= 1);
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
    let mut listed: Vec<String> = BOARDS
        .iter()
        .chain(BOOTLOADERS.iter())
        .map(|(b, _)| b.to_string())
        .chain(QEMU_DEMO.iter().map(|b| b.to_string()))
        .collect();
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

#[test]
fn only_a_double_ecc_error_in_the_state_partition_is_read_through() {
    use vlca_image::{ECCR_BK_ECC, ECCR_ECCD, ECCR_SYSF_ECC};
    let g474 = ChipId::Stm32g474re.partitions().expect("G474 partitions");
    // State at 0x0804_0000: bank 2, offset 0.
    let state = ECCR_ECCD | ECCR_BK_ECC | 0x0008;
    assert_eq!(g474.ecc_fail_address(state), 0x0804_0008);
    assert!(g474.ecc_error_tolerated(state));
    // The same offset in bank 1 is the bootloader's code; one past the state is DFU.
    assert!(!g474.ecc_error_tolerated(ECCR_ECCD | 0x0008));
    let dfu = ECCR_ECCD | ECCR_BK_ECC | g474.state.len;
    assert_eq!(g474.ecc_fail_address(dfu), g474.dfu.origin);
    assert!(!g474.ecc_error_tolerated(dfu));
    // ACTIVE, the system flash, and no double error at all.
    let active = ECCR_ECCD | (g474.active.origin - g474.bootloader.origin);
    assert!(!g474.ecc_error_tolerated(active));
    assert!(!g474.ecc_error_tolerated(state | ECCR_SYSF_ECC));
    assert!(!g474.ecc_error_tolerated(state & !ECCR_ECCD));
    // The single-bank G431: its state at 0x0800_4000, no bank bit.
    let g431 = ChipId::Stm32g431cb.partitions().expect("G431 partitions");
    assert!(g431.ecc_error_tolerated(ECCR_ECCD | 0x4000 | 0x7F8));
    assert!(!g431.ecc_error_tolerated(ECCR_ECCD | 0x4800));
}

#[test]
fn qemu_demo_memory_x_matches_its_partition_map() {
    use qemu_partitions as q;
    let r = |(origin, len): (u32, u32)| Region { origin, len };
    let map = [r(q::BOOTLOADER), r(q::STATE), r(q::ACTIVE), r(q::DFU)];
    let boot = read("qemu-bootloader");
    assert_eq!(partitions_of(&boot), map, "qemu-bootloader/memory.x");
    assert_eq!(
        region(&boot, "FLASH"),
        q::BOOTLOADER,
        "qemu-bootloader: FLASH is BOOTLOADER"
    );
    let app = read("qemu-update");
    assert_eq!(partitions_of(&app), map, "qemu-update/memory.x");
    assert_eq!(
        region(&app, "FLASH"),
        q::ACTIVE,
        "qemu-update: FLASH is ACTIVE"
    );
    assert_eq!(flash_offset(&app, ".image_header"), HEADER_OFFSET);
    assert_eq!(flash_offset(&app, "_stext"), HEADER_OFFSET + HEADER_LEN);
    // The RAM is the QEMU image's.
    let ram = ChipId::Mps2An386.memory_map();
    for text in [&boot, &app] {
        assert_eq!(region(text, "RAM"), (ram.ram_origin, ram.ram_len));
    }
    // embassy-boot's rules, inside SSRAM1 below its alias (one bank: it is RAM).
    let p = Partitions {
        bootloader: map[0],
        state: map[1],
        active: map[2],
        dfu: map[3],
        page: q::PAGE,
        write: q::WRITE,
        bank: q::ALIAS,
    };
    assert!(p.check(r((0, q::ALIAS))), "{p:?}");
}

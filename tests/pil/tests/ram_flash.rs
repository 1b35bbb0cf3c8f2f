//! The rules of the QEMU update demo's RAM-backed flash (`firmware/boards/qemu-flash.rs`), on
//! the host over a buffer: erase to 0xFF in pages, program aligned double words into erased
//! ones only (zeros excepted), and a refused write changes nothing. The end-to-end tests show
//! that embassy-boot and the update storage work over it; these show that it refuses what the
//! STM32G4's flash refuses.
use embedded_storage::nor_flash::{NorFlash, ReadNorFlash};

#[allow(dead_code)]
#[path = "../../../firmware/boards/qemu-partitions.rs"]
mod partitions;

#[allow(dead_code)] // `RamFlash::new` is the target's constructor
#[path = "../../../firmware/boards/qemu-flash.rs"]
mod flash;

use flash::{RamFlash, RamFlashError};

const PAGE: u32 = partitions::PAGE;

fn read(f: &mut RamFlash, offset: u32, n: usize) -> Vec<u8> {
    let mut out = vec![0; n];
    f.read(offset, &mut out).expect("read");
    out
}

#[test]
fn the_ram_flash_keeps_the_stm32g4_rules() {
    // Not erased at first, as QEMU's zeroed RAM.
    let mut memory = vec![0u8; 2 * PAGE as usize];
    // SAFETY: `memory` outlives `f` and is not touched otherwise while `f` is in use.
    let mut f = unsafe { RamFlash::over(&mut memory) };
    assert_eq!(f.capacity(), 2 * PAGE as usize);
    // Programming a double word that is not erased fails, and leaves it as it was.
    assert_eq!(f.write(0, &[1; 8]), Err(RamFlashError::NotErased));
    assert_eq!(read(&mut f, 0, 8), [0; 8]);
    // Erase works in whole pages only, and sets 0xFF.
    assert_eq!(f.erase(0, PAGE / 2), Err(RamFlashError::NotAligned));
    assert_eq!(f.erase(0, 3 * PAGE), Err(RamFlashError::OutOfBounds));
    f.erase(0, PAGE).expect("erase page 0");
    assert!(read(&mut f, 0, PAGE as usize).iter().all(|&b| b == 0xFF));
    assert_eq!(read(&mut f, PAGE, 8), [0; 8], "page 1 untouched");
    // Programming: aligned double words into erased ones.
    assert_eq!(f.write(4, &[1; 8]), Err(RamFlashError::NotAligned));
    assert_eq!(f.write(0, &[1; 4]), Err(RamFlashError::NotAligned));
    assert_eq!(
        f.write(2 * PAGE - 8, &[1; 16]),
        Err(RamFlashError::OutOfBounds)
    );
    f.write(0, &[0xA5; 16])
        .expect("program two erased double words");
    assert_eq!(
        read(&mut f, 0, 17),
        [[0xA5; 16].as_slice(), &[0xFF]].concat()
    );
    // A second program of the same double word fails, even one that only clears bits.
    assert_eq!(f.write(0, &[0x01; 8]), Err(RamFlashError::NotErased));
    // A write refused at its second double word leaves the first one erased too.
    f.write(24, &[0x77; 8]).expect("program 24..32");
    assert_eq!(f.write(16, &[0x5A; 16]), Err(RamFlashError::NotErased));
    assert_eq!(read(&mut f, 16, 8), [0xFF; 8]);
    // A double word of zeros goes over anything (StateGuard relies on it).
    f.write(0, &[0; 8])
        .expect("zeros over a programmed double word");
    assert_eq!(read(&mut f, 0, 16), [[0u8; 8], [0xA5; 8]].concat());
    // Reads stay inside the partition.
    let mut buf = [0u8; 2];
    assert_eq!(
        f.read(2 * PAGE - 1, &mut buf),
        Err(RamFlashError::OutOfBounds)
    );
}

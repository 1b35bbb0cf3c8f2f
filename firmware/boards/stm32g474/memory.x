/* STM32G474RET6 (DS12288) in dual-bank mode (option bit DBANK = 1, the factory setting): 512 KiB
   flash in two banks of 256 KiB, pages of 2 KiB (RM0440 §3.3.1); 128 KiB SRAM as SRAM1 (80 KiB)
   + SRAM2 (16 KiB) + CCM SRAM (32 KiB) aliased contiguously from 0x20000000 (RM0440 §2.2). */
/* The bootloader's partition map (firmware/boards/stm32g474-boot/memory.x holds the same):
   bootloader and ACTIVE in bank 1, state and DFU in bank 2, so that the application writes an
   update without stalling its own code (read-while-write, RM0440 §3.3.8). The application is
   linked for ACTIVE: FLASH is the ACTIVE partition. Both files are checked against vlca-image's
   ChipId::partitions and ChipId::memory_map by firmware/image/tests/memory_x.rs. */
MEMORY
{
  BOOTLOADER       : ORIGIN = 0x08000000, LENGTH = 24K
  ACTIVE           : ORIGIN = 0x08006000, LENGTH = 232K
  BOOTLOADER_STATE : ORIGIN = 0x08040000, LENGTH = 4K
  DFU              : ORIGIN = 0x08041000, LENGTH = 234K
  FLASH            : ORIGIN = 0x08006000, LENGTH = 232K
  RAM              : ORIGIN = 0x20000000, LENGTH = 128K
}

/* embassy-boot's FirmwareUpdater finds DFU and the state through these (offsets from the flash
   origin, where the embassy-stm32 flash driver addresses from 0, across both banks). */
__bootloader_state_start = ORIGIN(BOOTLOADER_STATE) - ORIGIN(BOOTLOADER);
__bootloader_state_end = ORIGIN(BOOTLOADER_STATE) + LENGTH(BOOTLOADER_STATE) - ORIGIN(BOOTLOADER);
__bootloader_dfu_start = ORIGIN(DFU) - ORIGIN(BOOTLOADER);
__bootloader_dfu_end = ORIGIN(DFU) + LENGTH(DFU) - ORIGIN(BOOTLOADER);
/* The update public key the bootloader carries (firmware/boards/<board>-boot, `.update_key`). */
__vlca_update_key = ORIGIN(BOOTLOADER) + 0x400;

/* The vlca image header (vlca-image: HEADER_OFFSET = 0x400, HEADER_LEN = 64) at a fixed offset
   after the vector table, relative to the application's start; code starts after it. */
_stext = ORIGIN(FLASH) + 0x440;
SECTIONS
{
  .image_header ORIGIN(FLASH) + 0x400 :
  {
    KEEP(*(.image_header));
  } > FLASH
} INSERT AFTER .vector_table;

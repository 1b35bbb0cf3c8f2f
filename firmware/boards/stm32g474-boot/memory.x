/* The STM32G474RE bootloader (embassy-boot). Dual-bank mode (DBANK = 1, the factory setting):
   512 KiB flash in two banks of 256 KiB, pages of 2 KiB (RM0440 §3.3.1); 128 KiB SRAM from
   0x20000000 (RM0440 §2.2). Bootloader and ACTIVE in bank 1, state and DFU in bank 2. The application's memory.x
   (firmware/boards/stm32g474/memory.x) holds the same partitions; both are checked against
   vlca-image's ChipId::partitions by firmware/image/tests/memory_x.rs. FLASH is the BOOTLOADER
   partition: the bootloader's own code. */
MEMORY
{
  BOOTLOADER       : ORIGIN = 0x08000000, LENGTH = 24K
  ACTIVE           : ORIGIN = 0x08006000, LENGTH = 232K
  BOOTLOADER_STATE : ORIGIN = 0x08040000, LENGTH = 4K
  DFU              : ORIGIN = 0x08041000, LENGTH = 234K
  FLASH            : ORIGIN = 0x08000000, LENGTH = 24K
  RAM              : ORIGIN = 0x20000000, LENGTH = 128K
}

/* embassy-boot's BootLoaderConfig::from_linkerfile_blocking reads the partitions as offsets
   from the flash origin (where the embassy-stm32 flash driver addresses from 0, across both banks). */
__bootloader_state_start = ORIGIN(BOOTLOADER_STATE) - ORIGIN(BOOTLOADER);
__bootloader_state_end = ORIGIN(BOOTLOADER_STATE) + LENGTH(BOOTLOADER_STATE) - ORIGIN(BOOTLOADER);
__bootloader_active_start = ORIGIN(ACTIVE) - ORIGIN(BOOTLOADER);
__bootloader_active_end = ORIGIN(ACTIVE) + LENGTH(ACTIVE) - ORIGIN(BOOTLOADER);
__bootloader_dfu_start = ORIGIN(DFU) - ORIGIN(BOOTLOADER);
__bootloader_dfu_end = ORIGIN(DFU) + LENGTH(DFU) - ORIGIN(BOOTLOADER);

/* The update public key (32 bytes, `.update_key`) at a fixed offset after the vector table, so
   that the application finds it at ORIGIN(BOOTLOADER) + 0x400 (`__vlca_update_key` in its
   memory.x); code starts after it. */
_stext = ORIGIN(FLASH) + 0x420;
SECTIONS
{
  .update_key ORIGIN(FLASH) + 0x400 :
  {
    KEEP(*(.update_key));
  } > FLASH
} INSERT AFTER .vector_table;

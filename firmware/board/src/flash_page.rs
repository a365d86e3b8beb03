//! The calibration page (last 4 KB sector of the 2 MB flash, see `memory.x`): read at boot
//! through XIP, programmed when the module asks (`Action::WriteFlash`).
//!
//! Hardware build: the bootrom's `flash_range_erase` (the whole 4 KB sector) and
//! `flash_range_program` (one 256-byte page), called from a RAM-resident routine with
//! interrupts off and XIP off, as the Pico SDK's `flash_range_program` does; XIP is then
//! re-entered with the bootrom's plain 03h read mode (slower than boot2's quad mode, but the
//! firmware runs from the XIP cache after the first pass of its main loop).
//!
//! Emulator build (`--features emulator`): rp2040js has no bootrom and no flash programming,
//! but its flash array accepts word stores through the XIP window, so the page is stored with
//! plain volatile writes; the harness reads it back from its flash image and keeps it across a
//! restart, which stands in for the erase and program cycle.

use meshtwin_firmware::calibration::PAGE_SIZE;

/// XIP address of the calibration page.
pub const CALIB_ADDR: usize = 0x101F_F000;
/// Offset of the calibration sector from the start of flash.
#[cfg(not(feature = "emulator"))]
const CALIB_OFFSET: u32 = (CALIB_ADDR - 0x1000_0000) as u32;
/// Flash sector size (erase granularity).
#[cfg(not(feature = "emulator"))]
const SECTOR: usize = 4096;

/// The page as stored (0xFF everywhere when erased).
pub fn read() -> [u8; PAGE_SIZE] {
    let mut page = [0u8; PAGE_SIZE];
    for (i, b) in page.iter_mut().enumerate() {
        // SAFETY: the calibration sector is mapped flash, readable through XIP.
        *b = unsafe { core::ptr::read_volatile((CALIB_ADDR + i) as *const u8) };
    }
    page
}

/// Programs `page` into the calibration sector (emulator stand-in: see the module docs).
#[cfg(feature = "emulator")]
pub fn write(page: &[u8; PAGE_SIZE]) {
    for (i, w) in page.chunks_exact(4).enumerate() {
        let v = u32::from_le_bytes([w[0], w[1], w[2], w[3]]);
        // SAFETY: only in the emulator build, whose flash array accepts these stores.
        unsafe { core::ptr::write_volatile((CALIB_ADDR + 4 * i) as *mut u32, v) };
    }
}

/// Programs `page` into the calibration sector: erase the sector, program the page.
/// Must run before the second core or any DMA touches flash (neither is used).
#[cfg(not(feature = "emulator"))]
pub fn write(page: &[u8; PAGE_SIZE]) {
    use rp2040_hal::rom_data;
    let f = RomFns {
        connect: rom_data::connect_internal_flash::ptr(),
        exit_xip: rom_data::flash_exit_xip::ptr(),
        erase: rom_data::flash_range_erase::ptr(),
        program: rom_data::flash_range_program::ptr(),
        flush: rom_data::flash_flush_cache::ptr(),
        enter_xip: rom_data::flash_enter_cmd_xip::ptr(),
    };
    // Copied to the stack (RAM): the source must not be in flash while XIP is off.
    let buf = *page;
    cortex_m::interrupt::free(|_| unsafe { write_in_ram(&f, &buf) });
}

#[cfg(not(feature = "emulator"))]
struct RomFns {
    connect: unsafe extern "C" fn(),
    exit_xip: unsafe extern "C" fn(),
    erase: unsafe extern "C" fn(u32, usize, u32, u8),
    program: unsafe extern "C" fn(u32, *const u8, usize),
    flush: unsafe extern "C" fn(),
    enter_xip: unsafe extern "C" fn(),
}

#[cfg(not(feature = "emulator"))]
#[unsafe(link_section = ".data.ram_func")]
#[inline(never)]
unsafe fn write_in_ram(f: &RomFns, page: &[u8; PAGE_SIZE]) {
    unsafe {
        (f.connect)();
        (f.exit_xip)();
        // The Pico SDK's arguments (64 KB block erase 0xD8 where a whole block is covered):
        // for one 4 KB sector the bootrom uses its 4 KB sector erase (0x20).
        (f.erase)(CALIB_OFFSET, SECTOR, 1 << 16, 0xD8);
        (f.program)(CALIB_OFFSET, page.as_ptr(), PAGE_SIZE);
        (f.flush)();
        (f.enter_xip)();
    }
}

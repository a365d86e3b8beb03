//! RP2040 board binary of a T-Module: runs `meshtwin_firmware::Module` on the hardware.
//!
//! Pins: UART0 TX/RX GPIO0/1 = port 0; UART1 TX/RX GPIO4/5 = port 1; PIO0 UARTs TX/RX
//! GPIO10/11 = port 2 and GPIO12/13 = port 3; USB CDC = port 4 (used on the relay); ADC0
//! (GPIO26) = probe A, ADC1 (GPIO27) = probe B through the DG2788A, whose select lines S0/S1 are
//! GPIO8/9. All links at 1 Mbaud 8N1. GPIO22 is the kind strap, read at boot with its pull-up:
//! tied low = actuated (motor drivers fitted), open = sensing. Band motors (actuated modules):
//! PWM GPIO14..=17 and direction GPIO18..=21 for bands 0..=3 (see `motor`). The calibration
//! page lives in the last flash sector (see `flash_page`) and is read at boot.
//!
//! Feature `emulator` builds the variant that runs in rp2040js (no bootrom there): rp2040-hal's
//! `disable-intrinsics`, the module ID read from flash at [`EMU_ID_ADDR`] (the harness writes
//! it) instead of the flash chip's unique ID, and the flash page stored without the bootrom.
#![no_std]
#![no_main]

#[cfg(not(feature = "emulator"))]
mod flash_id;
mod flash_page;
mod motor;
mod pio_uart;

use core::panic::PanicInfo;

use embedded_hal::digital::{InputPin, OutputPin};
use fugit::RateExtU32;
use meshtwin_firmware::ladder::Pull;
use meshtwin_firmware::packet::{ModuleKind, USB_PORT};
use meshtwin_firmware::{Action, Module, ModuleConfig};
use rp2040_hal::{
    Adc, Clock, Sio, Timer, Watchdog,
    adc::AdcPin,
    clocks::init_clocks_and_plls,
    gpio::{DynPullType, FunctionPio0, FunctionUart, Pins, PullNone},
    pac,
    pio::{PIOBuilder, PIOExt, PinDir, ShiftDirection},
    pwm::Slices,
    uart::{DataBits, StopBits, UartConfig, UartPeripheral},
    usb::UsbBus,
};
use usb_device::{class_prelude::UsbBusAllocator, prelude::*};
use usbd_serial::SerialPort;

/// Second-stage bootloader for the Pico's W25Q080 flash.
#[unsafe(link_section = ".boot2")]
#[used]
pub static BOOT2: [u8; 256] = rp2040_boot2::BOOT_LOADER_W25Q080;

const XTAL_HZ: u32 = 12_000_000;
const BAUD: u32 = 1_000_000;

/// Emulator build: where the harness puts the module's 64-bit ID (little-endian) in flash.
#[cfg(feature = "emulator")]
pub const EMU_ID_ADDR: usize = 0x101F_E000;

/// The module's 64-bit ID: the flash chip's unique ID, or in the emulator build the word the
/// harness wrote at [`EMU_ID_ADDR`].
fn module_id() -> u64 {
    #[cfg(feature = "emulator")]
    {
        // SAFETY: mapped flash, readable through XIP.
        unsafe { core::ptr::read_volatile(EMU_ID_ADDR as *const u64) }
    }
    #[cfg(not(feature = "emulator"))]
    {
        flash_id::unique_id()
    }
}

#[panic_handler]
fn panic(_: &PanicInfo) -> ! {
    cortex_m::interrupt::disable();
    loop {
        cortex_m::asm::wfi();
    }
}

/// Bytes popped from the module but not yet accepted by a port's hardware FIFO.
struct Staged {
    buf: [u8; 64],
    start: usize,
    end: usize,
}

impl Staged {
    const EMPTY: Staged = Staged {
        buf: [0; 64],
        start: 0,
        end: 0,
    };
    fn refill(&mut self, module: &mut Module, port: u8) -> &[u8] {
        if self.start == self.end {
            self.start = 0;
            self.end = module.pop_tx(port, &mut self.buf);
        }
        &self.buf[self.start..self.end]
    }
    fn consume(&mut self, n: usize) {
        self.start = (self.start + n).min(self.end);
    }
}

fn uart_config() -> UartConfig {
    UartConfig::new(BAUD.Hz(), DataBits::Eight, None, StopBits::One)
}

static mut MODULE: Module = Module::new_static(ModuleConfig {
    id: 0,
    kind: ModuleKind::Sensing,
    bands: 0x0F,
});
static mut USB_ALLOC: Option<UsbBusAllocator<UsbBus>> = None;

#[rp2040_hal::entry]
fn main() -> ! {
    let mut pac = pac::Peripherals::take().unwrap();
    let mut watchdog = Watchdog::new(pac.WATCHDOG);
    let clocks = init_clocks_and_plls(
        XTAL_HZ,
        pac.XOSC,
        pac.CLOCKS,
        pac.PLL_SYS,
        pac.PLL_USB,
        &mut pac.RESETS,
        &mut watchdog,
    )
    .ok()
    .unwrap();
    let sio = Sio::new(pac.SIO);
    let pins = Pins::new(
        pac.IO_BANK0,
        pac.PADS_BANK0,
        sio.gpio_bank0,
        &mut pac.RESETS,
    );
    let timer = Timer::new(pac.TIMER, &mut pac.RESETS, &clocks);

    // Kind strap: low = actuated.
    let mut strap = pins.gpio22.into_pull_up_input();
    cortex_m::asm::delay(1_000);
    let kind = if strap.is_low().unwrap_or(false) {
        ModuleKind::Actuated
    } else {
        ModuleKind::Sensing
    };
    let config = ModuleConfig {
        id: module_id(),
        kind,
        bands: 0x0F,
    };
    // SAFETY: the only reference to MODULE, taken once here; the module is started in place
    // (it is about 94 KB: building it on the stack would not fit).
    let module = unsafe { &mut *core::ptr::addr_of_mut!(MODULE) };
    let page = flash_page::read();
    module.start(config, Some(&page), timer.get_counter().ticks());

    // Band motors, off; driven only on actuated modules (the module sends no other motor action).
    let slices = Slices::new(pac.PWM, &mut pac.RESETS);
    let mut s7 = slices.pwm7;
    let mut s0 = slices.pwm0;
    s7.channel_a.output_to(pins.gpio14);
    s7.channel_b.output_to(pins.gpio15);
    s0.channel_a.output_to(pins.gpio16);
    s0.channel_b.output_to(pins.gpio17);
    let mut motors = motor::Motors::new(
        s7.into_mode(),
        s0.into_mode(),
        [
            pins.gpio18.into_push_pull_output().into_dyn_pin(),
            pins.gpio19.into_push_pull_output().into_dyn_pin(),
            pins.gpio20.into_push_pull_output().into_dyn_pin(),
            pins.gpio21.into_push_pull_output().into_dyn_pin(),
        ],
    );

    // Ports 0 and 1: hardware UARTs.
    let uart0 = UartPeripheral::new(
        pac.UART0,
        (
            pins.gpio0.into_function::<FunctionUart>(),
            pins.gpio1.into_function::<FunctionUart>(),
        ),
        &mut pac.RESETS,
    )
    .enable(uart_config(), clocks.peripheral_clock.freq())
    .unwrap();
    let uart1 = UartPeripheral::new(
        pac.UART1,
        (
            pins.gpio4.into_function::<FunctionUart>(),
            pins.gpio5.into_function::<FunctionUart>(),
        ),
        &mut pac.RESETS,
    )
    .enable(uart_config(), clocks.peripheral_clock.freq())
    .unwrap();

    // Ports 2 and 3: PIO UARTs.
    let (mut pio0, sm0, sm1, sm2, sm3) = pac.PIO0.split(&mut pac.RESETS);
    let tx_prog = pio0.install(&pio_uart::tx_program()).unwrap();
    let rx_prog = pio0.install(&pio_uart::rx_program()).unwrap();
    let (int, frac) = pio_uart::divisor(clocks.system_clock.freq().to_Hz(), BAUD);
    let _p10 = pins
        .gpio10
        .into_function::<FunctionPio0>()
        .into_pull_type::<PullNone>();
    let _p11 = pins
        .gpio11
        .into_function::<FunctionPio0>()
        .into_pull_type::<PullNone>();
    let _p12 = pins
        .gpio12
        .into_function::<FunctionPio0>()
        .into_pull_type::<PullNone>();
    let _p13 = pins
        .gpio13
        .into_function::<FunctionPio0>()
        .into_pull_type::<PullNone>();
    let tx_builder = |pin: u8, prog| {
        PIOBuilder::from_installed_program(prog)
            .out_pins(pin, 1)
            .side_set_pin_base(pin)
            .out_shift_direction(ShiftDirection::Right)
            .autopull(false)
            .clock_divisor_fixed_point(int, frac)
    };
    let rx_builder = |pin: u8, prog| {
        PIOBuilder::from_installed_program(prog)
            .in_pin_base(pin)
            .in_shift_direction(ShiftDirection::Right)
            .autopush(true)
            .push_threshold(8)
            .clock_divisor_fixed_point(int, frac)
    };
    // SAFETY: each shared program is used by state machines of the same PIO block only.
    let (mut sm_tx2, _, mut tx2) = tx_builder(10, unsafe { tx_prog.share() }).build(sm0);
    let (mut sm_rx2, mut rx2, _) = rx_builder(11, unsafe { rx_prog.share() }).build(sm1);
    let (mut sm_tx3, _, mut tx3) = tx_builder(12, tx_prog).build(sm2);
    let (mut sm_rx3, mut rx3, _) = rx_builder(13, rx_prog).build(sm3);
    sm_tx2.set_pins([(10, rp2040_hal::pio::PinState::High)]);
    sm_tx3.set_pins([(12, rp2040_hal::pio::PinState::High)]);
    sm_tx2.set_pindirs([(10, PinDir::Output)]);
    sm_tx3.set_pindirs([(12, PinDir::Output)]);
    sm_rx2.set_pindirs([(11, PinDir::Input)]);
    sm_rx3.set_pindirs([(13, PinDir::Input)]);
    let _running = (
        sm_tx2.start(),
        sm_rx2.start(),
        sm_tx3.start(),
        sm_rx3.start(),
    );

    // Analog switch select lines and the ADC with switchable pad pulls.
    let mut s0 = pins.gpio8.into_push_pull_output();
    let mut s1 = pins.gpio9.into_push_pull_output();
    let mut adc = Adc::new(pac.ADC, &mut pac.RESETS);
    let mut probe_a = Some(
        AdcPin::new(
            pins.gpio26
                .into_floating_input()
                .into_pull_type::<DynPullType>()
                .into_dyn_pin(),
        )
        .unwrap(),
    );
    let mut probe_b = Some(
        AdcPin::new(
            pins.gpio27
                .into_floating_input()
                .into_pull_type::<DynPullType>()
                .into_dyn_pin(),
        )
        .unwrap(),
    );

    // Port 4: USB CDC.
    // SAFETY: written once here before any other use.
    let usb_alloc = unsafe {
        let a = &mut *core::ptr::addr_of_mut!(USB_ALLOC);
        *a = Some(UsbBusAllocator::new(UsbBus::new(
            pac.USBCTRL_REGS,
            pac.USBCTRL_DPRAM,
            clocks.usb_clock,
            true,
            &mut pac.RESETS,
        )));
        a.as_ref().unwrap()
    };
    let mut serial = SerialPort::new(usb_alloc);
    let mut usb = UsbDeviceBuilder::new(usb_alloc, UsbVidPid(0x16c0, 0x27dd))
        .strings(&[StringDescriptors::default()
            .manufacturer("meshtwin")
            .product("T-Module relay")
            .serial_number("0")])
        .unwrap()
        // 64-byte control packets (full speed allows 8..=64; rp2040js's CDC host needs the
        // 9-byte configuration descriptor header in one packet).
        .max_packet_size_0(64)
        .unwrap()
        .device_class(usbd_serial::USB_CLASS_CDC)
        .build();

    let mut staged: [Staged; 5] = [
        Staged::EMPTY,
        Staged::EMPTY,
        Staged::EMPTY,
        Staged::EMPTY,
        Staged::EMPTY,
    ];
    // Transmit as much as each port accepts (after receiving, so that a frame passing through
    // leaves before the scan's ADC conversions, and again after the actions).
    macro_rules! transmit {
        () => {{
            let s = &mut staged;
            let chunk = s[0].refill(module, 0);
            if !chunk.is_empty()
                && let Ok(rest) = uart0.write_raw(chunk)
            {
                let n = chunk.len() - rest.len();
                s[0].consume(n);
            }
            let chunk = s[1].refill(module, 1);
            if !chunk.is_empty()
                && let Ok(rest) = uart1.write_raw(chunk)
            {
                let n = chunk.len() - rest.len();
                s[1].consume(n);
            }
            macro_rules! pio_send {
                ($port:expr, $tx:expr) => {{
                    let st = &mut s[$port as usize];
                    let chunk = st.refill(module, $port);
                    let mut n = 0;
                    for &b in chunk {
                        if !$tx.write(b as u32) {
                            break;
                        }
                        n += 1;
                    }
                    st.consume(n);
                }};
            }
            pio_send!(2u8, tx2);
            pio_send!(3u8, tx3);
            let st = &mut s[USB_PORT as usize];
            let chunk = st.refill(module, USB_PORT);
            if !chunk.is_empty()
                && let Ok(n) = serial.write(chunk)
            {
                st.consume(n);
            }
        }};
    }
    let mut rx = [0u8; 64];
    loop {
        let now = timer.get_counter().ticks();

        // Receive.
        if let Ok(n) = uart0.read_raw(&mut rx) {
            module.receive(0, &rx[..n], now);
        }
        if let Ok(n) = uart1.read_raw(&mut rx) {
            module.receive(1, &rx[..n], now);
        }
        while let Some(w) = rx2.read() {
            module.receive(2, &[(w >> 24) as u8], now);
        }
        while let Some(w) = rx3.read() {
            module.receive(3, &[(w >> 24) as u8], now);
        }
        if usb.poll(&mut [&mut serial])
            && let Ok(n) = serial.read(&mut rx)
        {
            module.receive(USB_PORT, &rx[..n], now);
        }

        transmit!();

        // Hardware actions.
        while let Some(a) = module.poll(now) {
            match a {
                Action::SetSwitch { select, pull } => {
                    let _ = if select & 1 != 0 {
                        s0.set_high()
                    } else {
                        s0.set_low()
                    };
                    let _ = if select & 2 != 0 {
                        s1.set_high()
                    } else {
                        s1.set_low()
                    };
                    let p = match pull {
                        Pull::Down => DynPullType::Down,
                        Pull::Up => DynPullType::Up,
                    };
                    for probe in [&mut probe_a, &mut probe_b] {
                        if let Some(ap) = probe.take() {
                            let mut pin = ap.release();
                            pin.set_pull_type(p);
                            *probe = AdcPin::new(pin).ok();
                        }
                    }
                }
                Action::SampleAdc => {
                    let a = probe_a.as_mut().and_then(|p| adc.read(p).ok()).unwrap_or(0);
                    let b = probe_b.as_mut().and_then(|p| adc.read(p).ok()).unwrap_or(0);
                    module.adc_sample(a, b);
                }
                Action::Motor { band, duty } => motors.set(band, duty),
                Action::WriteFlash(page) => flash_page::write(&page),
            }
        }
        transmit!();
    }
}

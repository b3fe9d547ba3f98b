/*
 * hal_avr.c - fw_hal.h on the ATmega328P (Arduino UNO, 16 MHz, avr-libc).
 *
 * Pin map (UNO pin / AVR port):
 *   D0/PD0 RXD, D1/PD1 TXD   UART0 115200 baud 8N1 (U2X, UBRR0 16, -2.1 %), RX and TX
 *                            interrupt-driven ring buffers
 *   D10/PB2 CS, D11/PB3 MOSI, D12/PB4 MISO (pull-up), D13/PB5 SCK
 *                            AMT22 encoder: SPI master mode 0, 1 MHz (datasheet max 2 MHz);
 *                            CS low -> 3 us -> byte -> 3 us -> byte -> 3 us -> CS high and at
 *                            least 40 us between reads (datasheet t_CLK, t_B, t_R). Command
 *                            0x00 0x00 reads the position. A missing encoder reads 0xFFFF
 *                            (pull-up), which fails the check bits.
 *   A4/PC4 SDA, A5/PC5 SCL   TWI master 400 kHz: MCP4725 at 0x62 (flexor regulator) and 0x63
 *                            (extensor regulator, A0 pin high), fast-mode write (2 bytes:
 *                            0000 d11..d8, d7..d0). Every TWI wait has a 500 us timeout; a
 *                            DAC that does not acknowledge makes hal_dac_write fail (flag
 *                            DAC_ERROR, retried every pass).
 *   A0/ADC0, A1/ADC1         flexor and extensor regulator pressure feedback, AVcc reference,
 *                            10-bit, ADC clock 125 kHz
 *   D2/PD2 DOUT, D3/PD3 SCK  HX711 #1, load cell 1 (flexion side)
 *   D4/PD4 DOUT, D5/PD5 SCK  HX711 #2, load cell 2 (extension side)
 *                            Load cells: two HX711 24-bit bridge ADCs, channel A gain 128,
 *                            RATE pin high (80 samples/s). Bit-banged, never waited for: every
 *                            main-loop pass collects a conversion from each HX711 whose DOUT
 *                            is low (25 clock pulses, interrupts off ~60 us). A reading older
 *                            than FW_LOADCELL_TIMEOUT_MS (50 ms, 4 conversions) is
 *                            LOADCELL_ERROR.
 *   Timer1                   micros: prescaler 8 (0.5 us ticks), overflow interrupt
 *   Watchdog                 wdt_enable(WDTO_250MS) in main, reset every pass; MCUSR is read
 *                            (and cleared) in .init3 before anything else, falling back to
 *                            r2 where the optiboot bootloader leaves it.
 */
#include "fw_hal.h"
#include "hal_avr.h"

#include <avr/interrupt.h>
#include <avr/io.h>
#include <avr/wdt.h>
#include <util/delay.h>
#include <util/twi.h>

#ifndef FW_LOADCELL_TIMEOUT_MS
#define FW_LOADCELL_TIMEOUT_MS 50u
#endif

#define UBRR_VALUE 16u
#define RX_SIZE 128u
#define TX_SIZE 128u
#define TWI_TIMEOUT_US 500u
#define DAC_FLEX_ADDR 0x62u
#define DAC_EXT_ADDR 0x63u
#define ENCODER_RELEASE_US 40u

/* ---- reset cause, read before anything else ---- */

static uint8_t reset_cause __attribute__((section(".noinit")));

void read_mcusr(void) __attribute__((naked, used, section(".init3")));
void read_mcusr(void)
{
    uint8_t boot_r2;
    __asm__ __volatile__("mov %0, r2" : "=r"(boot_r2));
    reset_cause = MCUSR;
    if (reset_cause == 0u) {
        reset_cause = boot_r2; /* optiboot clears MCUSR and passes it in r2 */
    }
    MCUSR = 0;
    wdt_disable();
}

uint8_t hal_reset_cause(void)
{
    return (uint8_t)(reset_cause & 0x0Fu);
}

void hal_wdt_kick(void)
{
    wdt_reset();
}

/* ---- Timer1 micros ---- */

static volatile uint32_t timer1_overflows;

ISR(TIMER1_OVF_vect)
{
    timer1_overflows++;
}

uint32_t hal_micros(void)
{
    uint8_t sreg = SREG;
    uint16_t ticks;
    uint32_t ovf;
    cli();
    ticks = TCNT1;
    ovf = timer1_overflows;
    if ((TIFR1 & _BV(TOV1)) && ticks < 0x8000u) {
        ovf++; /* overflow pending, not yet counted */
    }
    SREG = sreg;
    return (ovf << 15) + (ticks >> 1); /* 65536 ticks of 0.5 us = 32768 us */
}

/* ---- UART0 ---- */

static volatile uint8_t rx_buf[RX_SIZE];
static volatile uint8_t rx_head;
static volatile uint8_t rx_tail;
static volatile uint8_t tx_buf[TX_SIZE];
static volatile uint8_t tx_head;
static volatile uint8_t tx_tail;

ISR(USART_RX_vect)
{
    uint8_t b = UDR0;
    uint8_t next = (uint8_t)((rx_head + 1u) % RX_SIZE);
    if (next != rx_tail) {
        rx_buf[rx_head] = b;
        rx_head = next;
    } /* else overrun: the byte is lost and the frame fails its CRC */
}

ISR(USART_UDRE_vect)
{
    if (tx_tail == tx_head) {
        UCSR0B &= (uint8_t)~_BV(UDRIE0);
        return;
    }
    UDR0 = tx_buf[tx_tail];
    tx_tail = (uint8_t)((tx_tail + 1u) % TX_SIZE);
}

int hal_uart_read_byte(void)
{
    uint8_t b;
    if (rx_tail == rx_head) {
        return -1;
    }
    b = rx_buf[rx_tail];
    rx_tail = (uint8_t)((rx_tail + 1u) % RX_SIZE);
    return b;
}

void hal_uart_write(const uint8_t *data, size_t len)
{
    size_t i;
    for (i = 0; i < len; i++) {
        uint8_t next = (uint8_t)((tx_head + 1u) % TX_SIZE);
        if (next == tx_tail) {
            break; /* full: drop the rest, the host sees a bad frame */
        }
        tx_buf[tx_head] = data[i];
        tx_head = next;
    }
    UCSR0B |= _BV(UDRIE0);
}

uint16_t hal_uart_baud_div(void)
{
    return UBRR_VALUE;
}

/* ---- AMT22 over SPI ---- */

static uint32_t encoder_last_us;

static uint8_t spi_transfer(uint8_t out)
{
    uint16_t guard = 0;
    SPDR = out;
    while (!(SPSR & _BV(SPIF)) && ++guard < 2000u) {
    }
    return SPDR;
}

int hal_encoder_read(uint16_t *word)
{
    uint8_t hi;
    uint8_t lo;
    while ((uint32_t)(hal_micros() - encoder_last_us) < ENCODER_RELEASE_US) {
    }
    PORTB &= (uint8_t)~_BV(PB2);
    _delay_us(3);
    hi = spi_transfer(0x00);
    _delay_us(3);
    lo = spi_transfer(0x00);
    _delay_us(3);
    PORTB |= _BV(PB2);
    encoder_last_us = hal_micros();
    *word = (uint16_t)(((uint16_t)hi << 8) | lo);
    return 0; /* validity is the check bits' business (fw_encoder_check) */
}

/* ---- MCP4725 over TWI ---- */

/* Start the TWI action in TWCR and wait for it, at most TWI_TIMEOUT_US. Status or -1. */
static int twi_wait(uint8_t twcr)
{
    uint32_t t0 = hal_micros();
    TWCR = twcr;
    while (!(TWCR & _BV(TWINT))) {
        if ((uint32_t)(hal_micros() - t0) > TWI_TIMEOUT_US) {
            return -1;
        }
    }
    return TW_STATUS;
}

static void twi_stop(void)
{
    uint16_t guard = 0;
    TWCR = _BV(TWINT) | _BV(TWEN) | _BV(TWSTO);
    while ((TWCR & _BV(TWSTO)) && ++guard < 2000u) {
    }
    if (TWCR & _BV(TWSTO)) {
        TWCR = 0; /* bus stuck: reset the TWI unit */
        TWCR = _BV(TWEN);
    }
}

static int twi_send(uint8_t data, uint8_t expect)
{
    TWDR = data;
    return twi_wait(_BV(TWINT) | _BV(TWEN)) == expect ? 0 : -1;
}

/* MCP4725 fast-mode write: address+W, 0000 d11..d8, d7..d0. */
static int dac_write_one(uint8_t addr, uint16_t counts)
{
    int rc = -1;
    int st = twi_wait(_BV(TWINT) | _BV(TWSTA) | _BV(TWEN));
    if ((st == TW_START || st == TW_REP_START) &&
        twi_send((uint8_t)(addr << 1), TW_MT_SLA_ACK) == 0 &&
        twi_send((uint8_t)((counts >> 8) & 0x0Fu), TW_MT_DATA_ACK) == 0 &&
        twi_send((uint8_t)(counts & 0xFFu), TW_MT_DATA_ACK) == 0) {
        rc = 0;
    }
    twi_stop();
    return rc;
}

/* The two regulators are never set at once (PROTOCOL.md, mutual exclusion): each side going to
 * zero is written first, every one of them tried (a vent reaches every DAC that answers), and the
 * non-zero side only once they were all acknowledged: after a failed zero write the other side
 * keeps its old value (zero, while the failed side was the one set), and the core retries the
 * whole write on its next pass (DAC_ERROR). */
int hal_dac_write(uint16_t flex_counts, uint16_t ext_counts)
{
    int failed = 0;
    if (flex_counts != 0u && ext_counts != 0u) {
        return -1; /* fw_core vents on BOTH_SIDES before it gets here */
    }
    if (flex_counts == 0u) {
        failed |= dac_write_one(DAC_FLEX_ADDR, 0u) != 0;
    }
    if (ext_counts == 0u) {
        failed |= dac_write_one(DAC_EXT_ADDR, 0u) != 0;
    }
    if (failed) {
        return -1;
    }
    if (flex_counts != 0u) {
        return dac_write_one(DAC_FLEX_ADDR, flex_counts) != 0 ? -1 : 0;
    }
    if (ext_counts != 0u) {
        return dac_write_one(DAC_EXT_ADDR, ext_counts) != 0 ? -1 : 0;
    }
    return 0;
}

/* ---- ADC ---- */

static int adc_read_channel(uint8_t ch, uint16_t *out)
{
    uint16_t guard = 0;
    ADMUX = (uint8_t)(_BV(REFS0) | (ch & 0x0Fu));
    ADCSRA |= _BV(ADSC);
    while ((ADCSRA & _BV(ADSC)) && ++guard < 5000u) {
    }
    if (ADCSRA & _BV(ADSC)) {
        return -1;
    }
    *out = ADC;
    return 0;
}

int hal_adc_read(uint16_t *flex, uint16_t *ext)
{
    int a = adc_read_channel(0u, flex);
    int b = adc_read_channel(1u, ext);
    return (a != 0 || b != 0) ? -1 : 0;
}

/* ---- HX711 load cells ---- */

static int32_t loadcell[2];
static uint32_t loadcell_us[2];
static uint8_t loadcell_seen[2];

/* 24 data bits MSB first + 1 pulse (channel A, gain 128 next), sign-extended. */
static int32_t hx711_read(uint8_t dout_bit, uint8_t sck_bit)
{
    uint32_t v = 0;
    uint8_t i;
    uint8_t sreg = SREG;
    cli();
    for (i = 0; i < 25u; i++) {
        PORTD |= sck_bit;
        _delay_us(1);
        if (i < 24u) {
            v = (v << 1) | ((PIND & dout_bit) ? 1u : 0u);
        }
        PORTD &= (uint8_t)~sck_bit;
        _delay_us(1);
    }
    SREG = sreg;
    if (v & 0x800000u) {
        v |= 0xFF000000u;
    }
    return (int32_t)v;
}

void hal_avr_service(void)
{
    static const uint8_t dout[2] = {_BV(PD2), _BV(PD4)};
    static const uint8_t sck[2] = {_BV(PD3), _BV(PD5)};
    uint8_t i;
    for (i = 0; i < 2u; i++) {
        if (!(PIND & dout[i])) {
            loadcell[i] = hx711_read(dout[i], sck[i]);
            loadcell_us[i] = hal_micros();
            loadcell_seen[i] = 1;
        }
    }
}

int hal_loadcells_read(int32_t *lc1, int32_t *lc2)
{
    uint32_t now = hal_micros();
    const uint32_t limit = (uint32_t)FW_LOADCELL_TIMEOUT_MS * 1000u;
    *lc1 = loadcell[0];
    *lc2 = loadcell[1];
    if (!loadcell_seen[0] || !loadcell_seen[1] || (uint32_t)(now - loadcell_us[0]) > limit ||
        (uint32_t)(now - loadcell_us[1]) > limit) {
        return -1;
    }
    return 0;
}

/* ---- init ---- */

void hal_avr_init(void)
{
    /* UART0 115200 8N1, U2X */
    UBRR0 = UBRR_VALUE;
    UCSR0A = _BV(U2X0);
    UCSR0C = _BV(UCSZ01) | _BV(UCSZ00);
    UCSR0B = _BV(RXEN0) | _BV(TXEN0) | _BV(RXCIE0);
    /* Timer1 free-running, clk/8 */
    TCCR1A = 0;
    TCCR1B = _BV(CS11);
    TIMSK1 = _BV(TOIE1);
    /* SPI master, mode 0, clk/16 = 1 MHz; CS high; MISO pull-up */
    DDRB |= _BV(PB2) | _BV(PB3) | _BV(PB5);
    PORTB |= _BV(PB2) | _BV(PB4);
    SPCR = _BV(SPE) | _BV(MSTR) | _BV(SPR0);
    /* TWI 400 kHz: TWBR = (F_CPU / 400 kHz - 16) / 2, prescaler 1 */
    TWSR = 0;
    TWBR = (uint8_t)((F_CPU / 400000UL - 16UL) / 2UL);
    TWCR = _BV(TWEN);
    /* ADC: AVcc reference, clk/128 = 125 kHz */
    ADCSRA = _BV(ADEN) | _BV(ADPS2) | _BV(ADPS1) | _BV(ADPS0);
    DIDR0 = _BV(ADC0D) | _BV(ADC1D);
    /* HX711: SCK outputs low, DOUT inputs */
    DDRD |= _BV(PD3) | _BV(PD5);
    PORTD &= (uint8_t)~(_BV(PD3) | _BV(PD5));
    DDRD &= (uint8_t)~(_BV(PD2) | _BV(PD4));
    sei();
}

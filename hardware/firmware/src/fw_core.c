/*
 * fw_core.c - the rig logic of PROTOCOL.md on top of fw_hal.h: configuration by HELLO,
 * COMMAND limits (clamp + OVER_LIMIT), mutual exclusion of the two sides (BOTH_SIDES ->
 * vent), VENT, POLL -> SAMPLE, the 100 ms watchdog on device time, vent at boot, the
 * AMT22 check bits (encoder error -> vent). Paper Section III-A (the rig).
 */
#include "fw_core.h"

#include "fw_config.h"
#include "fw_hal.h"

#define WATCHDOG_US ((uint32_t)FW_WATCHDOG_MS * 1000u)
#define ENCODER_CHECK_US ((uint32_t)FW_ENCODER_CHECK_MS * 1000u)

uint16_t fw_dkpa_to_dac(uint16_t dkpa)
{
    uint32_t counts;
    if (dkpa >= FW_DAC_FULL_SCALE_DKPA) {
        return (uint16_t)FW_DAC_FULL_SCALE_COUNTS;
    }
    counts = ((uint32_t)dkpa * FW_DAC_FULL_SCALE_COUNTS + FW_DAC_FULL_SCALE_DKPA / 2u) /
             FW_DAC_FULL_SCALE_DKPA;
    return (uint16_t)counts;
}

static void write_dac(fw_core_t *c)
{
    if (hal_dac_write(fw_dkpa_to_dac(c->cmd_flex_dkpa), fw_dkpa_to_dac(c->cmd_ext_dkpa)) != 0) {
        c->dac_dirty = 1;
        c->flags |= FW_FLAG_DAC_ERROR;
    } else {
        c->dac_dirty = 0;
        c->flags &= (uint16_t)~FW_FLAG_DAC_ERROR;
    }
}

/* Set both sides; the DAC is written when a value changes, or always when force is set. */
static void set_points(fw_core_t *c, uint16_t flex, uint16_t ext, uint8_t force)
{
    uint8_t changed = (uint8_t)(flex != c->cmd_flex_dkpa || ext != c->cmd_ext_dkpa);
    c->cmd_flex_dkpa = flex;
    c->cmd_ext_dkpa = ext;
    if (changed || force) {
        write_dac(c);
    }
}

void fw_core_vent(fw_core_t *c)
{
    set_points(c, 0u, 0u, 1u);
}

uint16_t fw_core_flags(const fw_core_t *c)
{
    uint16_t f = c->flags;
    if (c->cmd_flex_dkpa == 0u && c->cmd_ext_dkpa == 0u) {
        f |= FW_FLAG_VENTED;
    }
    if (!c->configured) {
        f |= FW_FLAG_UNCONFIGURED;
    }
    if (c->encoder_bad) {
        f |= FW_FLAG_ENCODER_ERROR;
    }
    return f;
}

void fw_core_init(fw_core_t *c)
{
    fw_parser_init(&c->parser);
    c->configured = 0;
    c->refused_commands = 0;
    c->watchdog_armed = 0;
    c->encoder_bad = 0;
    c->max_flex_dkpa = 0;
    c->max_ext_dkpa = 0;
    c->loop_rate_hz = 0;
    c->last_cmd_seq = 0;
    c->reset_cause = hal_reset_cause();
    c->flags = FW_FLAG_BOOT;
    if (c->reset_cause & 0x08u) {
        c->flags |= FW_FLAG_WDT_RESET;
    }
    c->cmd_flex_dkpa = 0;
    c->cmd_ext_dkpa = 0;
    fw_core_vent(c); /* vent at boot, whatever the DACs powered up with */
    c->last_feed_us = hal_micros();
    c->last_encoder_us = c->last_feed_us;
}

static void send(uint8_t type, const void *msg)
{
    uint8_t body[FW_BODY_MAX];
    uint8_t wire[FW_WIRE_MAX];
    int n = fw_pack(type, msg, body);
    size_t w = fw_frame_encode(type, body, (size_t)n, wire, sizeof(wire));
    hal_uart_write(wire, w);
}

/* Read and verify the encoder; a failed check vents (PROTOCOL.md ENCODER_ERROR). */
static uint16_t check_encoder(fw_core_t *c, uint8_t *ok)
{
    uint16_t word = 0;
    c->last_encoder_us = hal_micros();
    *ok = (uint8_t)(hal_encoder_read(&word) == 0 && fw_encoder_check(word));
    c->encoder_bad = (uint8_t)!*ok;
    if (!*ok) {
        c->flags |= FW_FLAG_ENCODER_ERROR;
        fw_core_vent(c);
    }
    return word;
}

static void on_hello(fw_core_t *c, const fw_hello_t *h)
{
    fw_hello_reply_t r;
    c->configured = (uint8_t)(h->protocol_version == FW_PROTOCOL_VERSION);
    if (c->configured) {
        c->max_flex_dkpa = h->max_flex_dkpa < FW_MAX_DKPA ? h->max_flex_dkpa : FW_MAX_DKPA;
        c->max_ext_dkpa = h->max_ext_dkpa < FW_MAX_DKPA ? h->max_ext_dkpa : FW_MAX_DKPA;
        c->loop_rate_hz = h->loop_rate_hz;
        c->flags &= (uint16_t)~(FW_FLAG_WDT_RESET | FW_FLAG_OVER_LIMIT | FW_FLAG_BOTH_SIDES);
    }
    c->watchdog_armed = 0;
    fw_core_vent(c);
    r.protocol_version = FW_PROTOCOL_VERSION;
    r.fw_major = FW_VERSION_MAJOR;
    r.fw_minor = FW_VERSION_MINOR;
    r.fw_patch = FW_VERSION_PATCH;
    r.encoder_bits = FW_ENCODER_BITS;
    r.dac_full_scale_counts = FW_DAC_FULL_SCALE_COUNTS;
    r.dac_full_scale_dkpa = FW_DAC_FULL_SCALE_DKPA;
    r.adc_full_scale_counts = FW_ADC_FULL_SCALE_COUNTS;
    r.adc_full_scale_dkpa = FW_ADC_FULL_SCALE_DKPA;
    r.max_dkpa = FW_MAX_DKPA;
    r.watchdog_ms = FW_WATCHDOG_MS;
    r.configured = c->configured;
    r.reset_cause = c->reset_cause;
    r.baud_div = hal_uart_baud_div();
    send(FW_MSG_HELLO_REPLY, &r);
}

static void feed_watchdog(fw_core_t *c, uint16_t seq)
{
    c->last_feed_us = hal_micros();
    c->watchdog_armed = 1;
    c->last_cmd_seq = seq;
}

static void on_command(fw_core_t *c, const fw_command_t *m)
{
    uint16_t flex = m->flex_dkpa;
    uint16_t ext = m->ext_dkpa;
    if (!c->configured) {
        c->refused_commands = (uint8_t)(c->refused_commands + 1u);
        return;
    }
    feed_watchdog(c, m->seq);
    c->flags &= (uint16_t)~(FW_FLAG_WATCHDOG | FW_FLAG_BOOT | FW_FLAG_OVER_LIMIT |
                            FW_FLAG_BOTH_SIDES);
    if (flex != 0u && ext != 0u) {
        c->flags |= FW_FLAG_BOTH_SIDES;
        fw_core_vent(c);
        return;
    }
    if (flex > c->max_flex_dkpa || ext > c->max_ext_dkpa) {
        c->flags |= FW_FLAG_OVER_LIMIT;
        flex = flex > c->max_flex_dkpa ? c->max_flex_dkpa : flex;
        ext = ext > c->max_ext_dkpa ? c->max_ext_dkpa : ext;
    }
    if (c->encoder_bad) {
        fw_core_vent(c); /* no assistance while the encoder fails its check */
        return;
    }
    set_points(c, flex, ext, 0u);
}

static void on_poll(fw_core_t *c, uint16_t seq)
{
    fw_sample_t s;
    s.seq = seq;
    s.device_time_us = hal_micros();
    s.encoder_word = check_encoder(c, &s.encoder_ok);
    if (hal_loadcells_read(&s.loadcell_1, &s.loadcell_2) != 0) {
        c->flags |= FW_FLAG_LOADCELL_ERROR;
    }
    if (hal_adc_read(&s.p_flex_adc, &s.p_ext_adc) != 0) {
        s.p_flex_adc = 0;
        s.p_ext_adc = 0;
    }
    s.cmd_flex_dkpa = c->cmd_flex_dkpa;
    s.cmd_ext_dkpa = c->cmd_ext_dkpa;
    s.flags = fw_core_flags(c);
    s.frame_errors = fw_parser_errors(&c->parser);
    s.last_cmd_seq = c->last_cmd_seq;
    s.refused_commands = c->refused_commands;
    send(FW_MSG_SAMPLE, &s);
    /* latched sensor errors are reported once, then re-armed */
    c->flags &= (uint16_t)~(FW_FLAG_ENCODER_ERROR | FW_FLAG_LOADCELL_ERROR);
}

/* Act on one valid frame; a valid frame of a type the rig does not take is an error. */
static void dispatch(fw_core_t *c)
{
    uint8_t body[FW_BODY_MAX];
    size_t n = fw_parser_body(&c->parser, body, sizeof(body));
    uint8_t type = fw_parser_type(&c->parser);
    union {
        fw_hello_t hello;
        fw_command_t command;
        fw_seq_msg_t seq;
    } m;
    if (type == FW_MSG_HELLO && fw_unpack(type, body, n, &m.hello) == 0) {
        on_hello(c, &m.hello);
    } else if (type == FW_MSG_COMMAND && fw_unpack(type, body, n, &m.command) == 0) {
        on_command(c, &m.command);
    } else if (type == FW_MSG_VENT && fw_unpack(type, body, n, &m.seq) == 0) {
        feed_watchdog(c, m.seq.seq);
        fw_core_vent(c);
    } else if (type == FW_MSG_POLL && fw_unpack(type, body, n, &m.seq) == 0) {
        on_poll(c, m.seq.seq);
    } else {
        fw_parser_count_error(&c->parser);
    }
}

static void run_watchdog(fw_core_t *c)
{
#if FW_WATCHDOG_MS > 0
    if (c->watchdog_armed &&
        (uint32_t)(hal_micros() - c->last_feed_us) >= WATCHDOG_US - FW_WATCHDOG_MARGIN_US) {
        c->watchdog_armed = 0;
        c->flags |= FW_FLAG_WATCHDOG;
        fw_core_vent(c);
    }
#else
    (void)c; /* watchdog disabled: test builds only (make host-nowatchdog) */
#endif
}

void fw_core_step(fw_core_t *c)
{
    int b;
    uint8_t ok;
    hal_wdt_kick();
    /* input first: a COMMAND already waiting in the receive buffer feeds the watchdog before it is
     * checked, so a late pass (or the host build's process descheduled) does not vent on a command
     * that is already there; without input the check still runs on every pass */
    while ((b = hal_uart_read_byte()) >= 0) {
        if (fw_parser_feed(&c->parser, (uint8_t)b)) {
            dispatch(c);
        }
        run_watchdog(c);
    }
    run_watchdog(c);
    if ((uint32_t)(hal_micros() - c->last_encoder_us) >= ENCODER_CHECK_US) {
        (void)check_encoder(c, &ok);
    }
    if (c->dac_dirty) {
        write_dac(c);
    }
}

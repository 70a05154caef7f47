/*
 * mosquito-swarm ground station: serial frames in, PPM out, for an Arduino Nano (ATmega328P,
 * 16 MHz) driving the trainer port of a Spektrum DX6 (the paper's testbed, Section IV, Fig. 7).
 *
 * Serial (USART0, 115200 8N1): the frame of ground_station/framing.py, byte for byte:
 *     A5 5A | type | seq | n (1..8) | n x u16 LE | CRC-16/CCITT-FALSE LE over type..last word
 *   0x01 channels: pulse widths [us] of channels 1..n (THRO, AILE, ELEV, RUDD, aux...)
 *   0x02 arm:      word 0 = 1 arm, 0 disarm (disarmed: the PPM holds the failsafe values)
 *   0x03 config:   failsafe pulse widths [us] of channels 1..n
 *   0x81 status (sent): echoes the last sequence; word 0 flags (1 failsafe, 2 armed, 4 ready),
 *                       word 1 frames dropped by the parser (bad CRC or length), wrapping
 * The parser is byte-wise: it hunts for A5 5A, checks n and the CRC, and after a bad frame
 * resumes the hunt one byte after the false start. Every valid frame is answered with a status
 * frame; one is also sent at boot (READY) and whenever the failsafe state changes.
 *
 * PPM (OC1A = PB1 = Arduino pin D9): Timer1 in CTC mode at 0.5 us per tick (16 MHz / 8) toggles
 * the pin in hardware on every compare match, so edges do not depend on interrupt latency. One
 * 22.5 ms frame = for each channel a PULSE_US pulse followed by a gap, leading edges spaced by
 * the channel's pulse width, then a closing pulse and the sync gap. The compare ISR programs the
 * length of the interval that has just begun. The channel values are double-buffered: the main
 * loop writes `pending`; the ISR copies it to `active` only at the start of the sync gap, so a
 * frame is never a mix of two commands. At the same point it applies the failsafe: when
 * disarmed, or when no valid channels frame has arrived for FAILSAFE_MS (100 ms), the next
 * frame carries the failsafe values. The LED (PB5, D13) is on while in failsafe.
 *
 * Build options (see Makefile): PPM_CHANNELS (default 8), PPM_INVERTED (0: idle low, pulses
 * high; 1: idle high, pulses low), F_CPU.
 */
#include <avr/interrupt.h>
#include <avr/io.h>
#include <avr/sleep.h>
#include <stdint.h>
#include <string.h>
#include <util/crc16.h>

#ifndef F_CPU
#define F_CPU 16000000UL
#endif
#ifndef PPM_CHANNELS
#define PPM_CHANNELS 8
#endif
#ifndef PPM_INVERTED
#define PPM_INVERTED 0
#endif
#define BAUD 115200UL
#define FRAME_US 22500U
#define PULSE_US 300U
#define FAILSAFE_MS 100U
#define US_MIN 800U
#define US_MAX 2200U
#define TICKS_PER_US 2U /* Timer1 at F_CPU / 8 */

#define START0 0xA5
#define START1 0x5A
#define T_CHANNELS 0x01
#define T_ARM 0x02
#define T_CONFIG 0x03
#define T_STATUS 0x81
#define F_FAILSAFE 0x01
#define F_ARMED 0x02
#define F_READY 0x04
#define MAX_WORDS 8
#define MAX_FRAME (5 + 2 * MAX_WORDS + 2)

#if PPM_CHANNELS < 1 || PPM_CHANNELS > MAX_WORDS
#error "PPM_CHANNELS must be 1..8"
#endif

/* ---- shared between the main loop and the ISRs ------------------------------------------ */
static volatile uint32_t millis_now;           /* Timer0, 1 ms */
static volatile uint16_t pending[PPM_CHANNELS]; /* [us], written by the main loop */
static volatile uint8_t pending_fresh;
static volatile uint16_t failsafe_us[PPM_CHANNELS];
static volatile uint32_t last_valid_ms;
static volatile uint8_t armed;
static volatile uint8_t in_failsafe = 1;       /* what the current PPM frame carries */
static volatile uint8_t failsafe_changed;

/* ---- ISR-only PPM state ------------------------------------------------------------------- */
static uint16_t active[PPM_CHANNELS]; /* [ticks] */
static uint8_t step;                  /* 0 .. 2 * PPM_CHANNELS + 1 */

/* ---- UART receive ring ------------------------------------------------------------------- */
#define RX_SIZE 64
static volatile uint8_t rx_buf[RX_SIZE];
static volatile uint8_t rx_head, rx_tail;

ISR(USART_RX_vect) {
    uint8_t b = UDR0;
    uint8_t next = (uint8_t)((rx_head + 1) % RX_SIZE);
    if (next != rx_tail) {
        rx_buf[rx_head] = b;
        rx_head = next;
    }
}

ISR(TIMER0_COMPA_vect) { millis_now++; }

static uint16_t clamp_us(uint16_t us) {
    return us < US_MIN ? US_MIN : (us > US_MAX ? US_MAX : us);
}

/* Sync gap begins: swap the double buffer or fall back to the failsafe values. */
static void start_of_sync(void) {
    uint8_t fs = !armed || (uint32_t)(millis_now - last_valid_ms) >= FAILSAFE_MS;
    uint8_t i;
    if (fs) {
        for (i = 0; i < PPM_CHANNELS; i++) active[i] = failsafe_us[i] * TICKS_PER_US;
    } else if (pending_fresh || in_failsafe) {
        for (i = 0; i < PPM_CHANNELS; i++) active[i] = pending[i] * TICKS_PER_US;
        pending_fresh = 0;
    }
    if (fs != in_failsafe) {
        in_failsafe = fs;
        failsafe_changed = 1;
    }
}

/* Compare match: an edge was just produced and a new interval began; program its length. */
ISR(TIMER1_COMPA_vect) {
    uint16_t ticks;
    if (step & 1) { /* a gap after a pulse */
        uint8_t ch = step >> 1;
        if (ch < PPM_CHANNELS) {
            ticks = active[ch] - PULSE_US * TICKS_PER_US;
        } else { /* the sync gap: the frame's remainder */
            uint32_t used = PULSE_US * TICKS_PER_US;
            uint8_t i;
            for (i = 0; i < PPM_CHANNELS; i++) used += active[i];
            ticks = (uint16_t)((uint32_t)FRAME_US * TICKS_PER_US - used);
        }
    } else {
        ticks = PULSE_US * TICKS_PER_US;
    }
    OCR1A = ticks - 1;
    if (step == 2 * PPM_CHANNELS + 1) {
        start_of_sync(); /* after the sync length was computed from the frame just sent */
        step = 0;
    } else {
        step++;
    }
}

/* ---- serial out ----------------------------------------------------------------------------- */
static void uart_put(uint8_t b) {
    while (!(UCSR0A & _BV(UDRE0))) {
    }
    UDR0 = b;
}

static uint8_t last_seq;
static uint16_t drops;

static void send_status(void) {
    uint8_t f[5 + 4 + 2];
    uint8_t flags = F_READY;
    uint16_t crc = 0xFFFF;
    uint8_t i;
    cli();
    if (in_failsafe) flags |= F_FAILSAFE;
    if (armed) flags |= F_ARMED;
    sei();
    f[0] = START0; f[1] = START1; f[2] = T_STATUS; f[3] = last_seq; f[4] = 2;
    f[5] = flags; f[6] = 0; f[7] = (uint8_t)drops; f[8] = (uint8_t)(drops >> 8);
    for (i = 2; i < 9; i++) crc = _crc_xmodem_update(crc, f[i]); /* 0x1021, MSB first */
    f[9] = (uint8_t)crc; f[10] = (uint8_t)(crc >> 8);
    for (i = 0; i < sizeof f; i++) uart_put(f[i]);
}

/* ---- frame parser --------------------------------------------------------------------------- */
static uint8_t buf[MAX_FRAME];
static uint8_t len;

static void drop_to_next_start(void) {
    uint8_t i;
    for (i = 1; i < len && buf[i] != START0; i++) {
    }
    memmove(buf, buf + i, len - i);
    len -= i;
}

static void handle(uint8_t type, uint8_t n, const uint8_t *w) {
    uint8_t i;
    switch (type) {
    case T_CHANNELS:
        cli();
        for (i = 0; i < n && i < PPM_CHANNELS; i++)
            pending[i] = clamp_us((uint16_t)(w[2 * i] | (w[2 * i + 1] << 8)));
        pending_fresh = 1;
        last_valid_ms = millis_now;
        sei();
        break;
    case T_ARM:
        cli();
        armed = (w[0] | w[1]) != 0;
        last_valid_ms = millis_now; /* arming starts the 100 ms window afresh */
        sei();
        break;
    case T_CONFIG:
        cli();
        for (i = 0; i < n && i < PPM_CHANNELS; i++)
            failsafe_us[i] = clamp_us((uint16_t)(w[2 * i] | (w[2 * i + 1] << 8)));
        sei();
        break;
    default:
        return; /* valid CRC, not ours (e.g. a status frame looped back): ignore */
    }
    send_status();
}

static void parse(void) {
    for (;;) {
        uint8_t n, total, i;
        uint16_t crc;
        if (len == 0) return;
        if (buf[0] != START0) { drop_to_next_start(); continue; }
        if (len < 2) return;
        if (buf[1] != START1) { drop_to_next_start(); continue; }
        if (len < 5) return;
        n = buf[4];
        if (n < 1 || n > MAX_WORDS) { drops++; drop_to_next_start(); continue; }
        total = 5 + 2 * n + 2;
        if (len < total) return;
        crc = 0xFFFF;
        for (i = 2; i < total - 2; i++) crc = _crc_xmodem_update(crc, buf[i]);
        if (crc != (uint16_t)(buf[total - 2] | (buf[total - 1] << 8))) {
            drops++;
            drop_to_next_start();
            continue;
        }
        last_seq = buf[3];
        handle(buf[2], n, buf + 5);
        len = 0; /* bytes are parsed as they arrive: a complete frame is the whole buffer */
        return;
    }
}

static void feed(uint8_t b) {
    buf[len++] = b;
    parse();
}

/* ---- set-up ------------------------------------------------------------------------------- */
static void setup(void) {
    uint8_t i;
    static const uint16_t defaults[8] = {1000, 1500, 1500, 1500, 1500, 1500, 1500, 1500};
    for (i = 0; i < PPM_CHANNELS; i++) {
        failsafe_us[i] = defaults[i];
        pending[i] = defaults[i];
        active[i] = defaults[i] * TICKS_PER_US;
    }
    DDRB |= _BV(DDB5); /* LED */

    /* USART0 115200 8N1, double speed: UBRR = F_CPU / (8 * baud) - 1 = 16 (2.1 % error) */
    UCSR0A = _BV(U2X0);
    UBRR0 = (uint16_t)(F_CPU / (8UL * BAUD) - 1);
    UCSR0C = _BV(UCSZ01) | _BV(UCSZ00);
    UCSR0B = _BV(RXEN0) | _BV(TXEN0) | _BV(RXCIE0);

    /* Timer0: CTC, F_CPU / 64 / 250 = 1 kHz */
    TCCR0A = _BV(WGM01);
    OCR0A = (uint8_t)(F_CPU / 64 / 1000 - 1);
    TIMSK0 = _BV(OCIE0A);
    TCCR0B = _BV(CS01) | _BV(CS00);

    /* Timer1: CTC (TOP = OCR1A), F_CPU / 8 = 2 MHz, toggle OC1A on compare match */
    PORTB &= ~_BV(PORTB1);
    DDRB |= _BV(DDB1);
    TCCR1A = _BV(COM1A0);
    TCCR1B = _BV(WGM12);
    TCNT1 = 0;
    /* The OC1A latch starts low. Normal polarity: low is idle, so the interval now starting
     * is a (first) sync gap. Inverted: low is a pulse, so it is channel 1's leading pulse and
     * every later toggle lands in phase. (No FOC1A needed, which simavr 1.6 lacks.) */
#if PPM_INVERTED
    step = 1;
    OCR1A = PULSE_US * TICKS_PER_US - 1;
#else
    step = 0;
    OCR1A = 4000U * TICKS_PER_US - 1;
#endif
    TIMSK1 = _BV(OCIE1A);
    TCCR1B |= _BV(CS11);
}

int main(void) {
    setup();
    sei();
    send_status(); /* READY */
    set_sleep_mode(SLEEP_MODE_IDLE);
    for (;;) {
        uint8_t changed;
        while (rx_tail != rx_head) {
            uint8_t b = rx_buf[rx_tail];
            rx_tail = (uint8_t)((rx_tail + 1) % RX_SIZE);
            feed(b);
        }
        cli();
        changed = failsafe_changed;
        failsafe_changed = 0;
        if (in_failsafe) PORTB |= _BV(PORTB5);
        else PORTB &= ~_BV(PORTB5);
        sei();
        if (changed) send_status();
        cli();
        if (rx_tail == rx_head && !failsafe_changed) {
            sleep_enable();
            sei(); /* the instruction after sei runs before any interrupt: no lost wake-up */
            sleep_cpu();
            sleep_disable();
        } else {
            sei();
        }
    }
}

/*
 * simavr harness for ppm.c: runs the ELF on a simulated ATmega328P at 16 MHz, bridges USART0 to
 * a pseudo-terminal, and reports on stdout, one event per line, stamped with the simulated
 * cycle counter (16 cycles = 1 us):
 *
 *   PTY <path>            the slave end to open with serial.serial_for_url (first line)
 *   E <cycle> <level>     the PPM output pin PB1 (OC1A, Arduino D9) changed to level 0/1
 *   R <cycle> <byte>      a byte (hex) was handed to the simulated UART receiver
 *   T <cycle> <byte>      the firmware transmitted a byte (also written to the pty)
 *   END <cycle>           the run stopped (SIGINT/SIGTERM or --seconds elapsed)
 *
 * simavr 1.6 sleeps in wall-clock time while the firmware sleeps, so the simulation runs at
 * about real time and a host can talk to it through the pty. Built by the test with
 *   gcc harness.c $(pkg-config --cflags --libs simavr) -lelf -lutil -o harness
 * Usage: harness FIRMWARE.elf [--seconds S]
 */
#include <errno.h>
#include <fcntl.h>
#include <pty.h>
#include <signal.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <termios.h>
#include <unistd.h>

#include "avr_ioport.h"
#include "avr_uart.h"
#include "sim_avr.h"
#include "sim_elf.h"
#include "sim_irq.h"

#define FREQ 16000000UL
#define POLL_CYCLES 800 /* look at the pty every 50 us of simulated time */

static volatile sig_atomic_t stop;
static avr_t *avr;
static int master = -1;
static int uart_full;
static int pin_level = -1;
static avr_irq_t *uart_in;

static void on_signal(int sig) {
    (void)sig;
    stop = 1;
}

static void on_pin(struct avr_irq_t *irq, uint32_t value, void *param) {
    (void)irq;
    (void)param;
    int level = value ? 1 : 0;
    if (level != pin_level) {
        pin_level = level;
        printf("E %llu %d\n", (unsigned long long)avr->cycle, level);
    }
}

static void on_uart_out(struct avr_irq_t *irq, uint32_t value, void *param) {
    (void)irq;
    (void)param;
    uint8_t b = (uint8_t)value;
    printf("T %llu %02x\n", (unsigned long long)avr->cycle, b);
    if (master >= 0) {
        ssize_t n = write(master, &b, 1);
        (void)n; /* nobody listening yet: the byte is lost, as on a real wire */
    }
}

static void on_xoff(struct avr_irq_t *irq, uint32_t value, void *param) {
    (void)irq;
    (void)param;
    uart_full = value ? 1 : 0;
}

static void on_xon(struct avr_irq_t *irq, uint32_t value, void *param) {
    (void)irq;
    (void)param;
    if (value) uart_full = 0;
}

static uint8_t rx[4096];
static size_t rx_len;

static void pump(void) {
    if (rx_len < sizeof rx) {
        ssize_t n = read(master, rx + rx_len, sizeof rx - rx_len);
        if (n > 0) rx_len += (size_t)n;
    }
    size_t k = 0;
    while (k < rx_len && !uart_full) {
        printf("R %llu %02x\n", (unsigned long long)avr->cycle, rx[k]);
        avr_raise_irq(uart_in, rx[k]);
        k++;
    }
    memmove(rx, rx + k, rx_len - k);
    rx_len -= k;
}

int main(int argc, char **argv) {
    double seconds = 60.0;
    if (argc < 2) {
        fprintf(stderr, "usage: %s FIRMWARE.elf [--seconds S]\n", argv[0]);
        return 2;
    }
    for (int i = 2; i < argc; i++) {
        if (!strcmp(argv[i], "--seconds") && i + 1 < argc) seconds = atof(argv[++i]);
    }
    setvbuf(stdout, NULL, _IOLBF, 0);
    signal(SIGINT, on_signal);
    signal(SIGTERM, on_signal);

    elf_firmware_t fw;
    memset(&fw, 0, sizeof fw);
    if (elf_read_firmware(argv[1], &fw) != 0) {
        fprintf(stderr, "harness: cannot read %s\n", argv[1]);
        return 2;
    }
    avr = avr_make_mcu_by_name("atmega328p");
    if (!avr) {
        fprintf(stderr, "harness: simavr has no atmega328p core\n");
        return 2;
    }
    avr_init(avr);
    avr->log = LOG_ERROR;
    avr_load_firmware(avr, &fw);
    avr->frequency = FREQ;

    int slave;
    char name[256];
    if (openpty(&master, &slave, name, NULL, NULL) != 0) {
        perror("harness: openpty");
        return 2;
    }
    struct termios tio;
    tcgetattr(slave, &tio);
    cfmakeraw(&tio);
    tcsetattr(slave, TCSANOW, &tio); /* keep `slave` open: the master never sees a hang-up */
    fcntl(master, F_SETFL, fcntl(master, F_GETFL) | O_NONBLOCK);
    printf("PTY %s\n", name);

    avr_irq_register_notify(avr_io_getirq(avr, AVR_IOCTL_IOPORT_GETIRQ('B'), 1), on_pin, NULL);
    uart_in = avr_io_getirq(avr, AVR_IOCTL_UART_GETIRQ('0'), UART_IRQ_INPUT);
    avr_irq_register_notify(avr_io_getirq(avr, AVR_IOCTL_UART_GETIRQ('0'), UART_IRQ_OUTPUT),
                            on_uart_out, NULL);
    avr_irq_register_notify(avr_io_getirq(avr, AVR_IOCTL_UART_GETIRQ('0'), UART_IRQ_OUT_XOFF),
                            on_xoff, NULL);
    avr_irq_register_notify(avr_io_getirq(avr, AVR_IOCTL_UART_GETIRQ('0'), UART_IRQ_OUT_XON),
                            on_xon, NULL);

    avr_cycle_count_t end = (avr_cycle_count_t)(seconds * FREQ);
    avr_cycle_count_t next_poll = 0;
    while (!stop && avr->cycle < end) {
        int state = avr_run(avr);
        if (state == cpu_Done || state == cpu_Crashed) {
            fprintf(stderr, "harness: firmware stopped (state %d)\n", state);
            break;
        }
        if (avr->cycle >= next_poll) {
            pump();
            next_poll = avr->cycle + POLL_CYCLES;
        }
    }
    printf("END %llu\n", (unsigned long long)avr->cycle);
    fflush(stdout);
    close(master);
    close(slave);
    return 0;
}

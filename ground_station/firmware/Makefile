# Arduino Nano (ATmega328P, 16 MHz) firmware: serial frames in, PPM out (ppm.c).
#
#   make                      build $(BUILD)/ppm.elf and ppm.hex
#   make POLARITY=inverted    idle high, low pulses (if the transmitter wants negative PPM)
#   make CHANNELS=6           emit 6 PPM channels instead of 8
#   make flash PORT=/dev/ttyUSB0    upload with avrdude through the Nano's bootloader
#   make size                 flash and RAM use
#
# The tests (tests/ground_station/test_firmware.py) build into a temporary BUILD directory and
# run the ELF in simavr. Install the toolchain with ./install-toolchain.sh (Debian, as root).
MCU      ?= atmega328p
F_CPU    ?= 16000000UL
CHANNELS ?= 8
POLARITY ?= normal
BUILD    ?= build
PORT     ?= /dev/ttyUSB0
# Nano clones with the old bootloader: BAUD_UPLOAD=57600 (avrdude says "not in sync" otherwise)
BAUD_UPLOAD ?= 115200

ifeq ($(POLARITY),inverted)
INVERTED := 1
else ifeq ($(POLARITY),normal)
INVERTED := 0
else
$(error POLARITY must be normal or inverted, not $(POLARITY))
endif

CC      := avr-gcc
OBJCOPY := avr-objcopy
CFLAGS  := -mmcu=$(MCU) -DF_CPU=$(F_CPU) -DPPM_CHANNELS=$(CHANNELS) -DPPM_INVERTED=$(INVERTED) \
           -Os -std=gnu99 -Wall -Wextra -Werror -ffunction-sections -fdata-sections
LDFLAGS := -mmcu=$(MCU) -Wl,--gc-sections

.PHONY: all flash size clean

all: $(BUILD)/ppm.elf $(BUILD)/ppm.hex

$(BUILD)/ppm.elf: ppm.c Makefile
	@mkdir -p $(BUILD)
	$(CC) $(CFLAGS) $(LDFLAGS) -o $@ ppm.c

$(BUILD)/ppm.hex: $(BUILD)/ppm.elf
	$(OBJCOPY) -O ihex -R .eeprom $< $@

flash: $(BUILD)/ppm.hex
	avrdude -p m328p -c arduino -P $(PORT) -b $(BAUD_UPLOAD) -D -U flash:w:$<:i

size: $(BUILD)/ppm.elf
	avr-size --mcu=$(MCU) -C $<

clean:
	rm -rf $(BUILD)

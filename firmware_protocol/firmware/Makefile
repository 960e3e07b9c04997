# ballplate firmware for an Arduino Uno/Nano (ATmega328P, 16 MHz) with the Debian AVR toolchain
# (apt-get install gcc-avr avr-libc binutils-avr), and the simavr harness that runs the same ELF
# on a simulated MCU (apt-get install libsimavr-dev libsimavr2).
#
#   make                              build/ballplate.elf and .hex, sizes checked against the budget
#   make CALIBRATION=rig.json         servo pulse mapping from that calibration's servo section
#   make RIG=moab                     the firmware for a rig (built-in name or rig file): its servo
#                                     count (BP_SERVO_COUNT 2 or 3; with 3, servo 3 on pin 3) in the
#                                     generated header; with CALIBRATION too, that pulse mapping
#   make SERVO_COUNT=3                three servos with the standard pulse mapping (no header)
#   make BAUD=115200                  another line speed (default: BP_DEFAULT_BAUD, 250000)
#   make TOUCH=1                      with a 4-wire touch panel on A2..A5 (bp_touch_avr.c,
#                                     docs/hardware.md): TOUCH_PANEL, TOUCH_SAMPLE
#   make harness                      build/bp_simavr, the simulated-MCU harness (host program)
#   make flash PORT=/dev/ttyUSB0      avrdude through the board's bootloader (docs/hardware.md)
#   make BUILD=/some/dir ...          build somewhere else (the Python side uses a cache folder)

MCU ?= atmega328p
F_CPU ?= 16000000UL
BUILD ?= build
BAUD ?=
CALIBRATION ?=
TOUCH ?= 0
RIG ?=
SERVO_COUNT ?=
PYTHON ?= python3
PORT ?= /dev/ttyUSB0
PROGRAMMER ?= arduino
UPLOAD_BAUD ?= 115200
# the budget of the issue: a quarter of a 328P's flash, half of its RAM
FLASH_BUDGET ?= 16384
RAM_BUDGET ?= 1024

AVR_CC ?= avr-gcc
AVR_OBJCOPY ?= avr-objcopy
AVR_SIZE ?= avr-size
CC ?= cc

SRC := ballplate/src
FW_SOURCES := $(SRC)/bp_protocol.c $(SRC)/bp_device.c $(SRC)/bp_servo_pulse.c $(SRC)/bp_avr.c avr/main.c
ifeq ($(TOUCH),1)
FW_SOURCES += $(SRC)/bp_touch.c $(SRC)/bp_touch_avr.c
# The panel takes Timer0; a three-servo build has Timer0 as the ms clock and Timer2 on servo 3
# (docs/hardware.md, the timer budget): no timer is left, so refuse the combination.
TOUCH_SERVO_COUNT := $(or $(SERVO_COUNT),$(if $(RIG),$(shell $(PYTHON) -c 'import sys; from ballplate.rigs import load_rig; print(load_rig(sys.argv[1]).servo_count)' '$(RIG)' 2>/dev/null)))
ifeq ($(TOUCH_SERVO_COUNT),3)
$(error TOUCH=1 needs a two-servo build: with three servos Timer0 is the ms clock and Timer2 drives servo 3, so no timer is left for the panel (docs/hardware.md, timer budget))
endif
endif
FW_HEADERS := $(wildcard $(SRC)/*.h)
FW_DEFS := -DF_CPU=$(F_CPU) $(if $(BAUD),-DBP_BAUD=$(BAUD)UL) \
           $(if $(CALIBRATION)$(RIG),-DBP_HAVE_SERVO_CONFIG) \
           $(if $(SERVO_COUNT),-DBP_SERVO_COUNT=$(SERVO_COUNT)) $(if $(filter 1,$(TOUCH)),-DBP_TOUCH)
FW_CFLAGS := -mmcu=$(MCU) -std=c99 -Os -Wall -Wextra -Werror -ffunction-sections -fdata-sections \
             -I$(SRC) -I$(BUILD) $(FW_DEFS)
FW_LDFLAGS := -mmcu=$(MCU) -Wl,--gc-sections

HARNESS_CFLAGS := -std=gnu99 -O2 -Wall -Wextra -I/usr/include/simavr -I/usr/include/simavr/avr
HARNESS_LIBS := -lsimavr -lm

.PHONY: all firmware harness size flash clean
all: firmware

firmware: $(BUILD)/ballplate.elf $(BUILD)/ballplate.hex size

$(BUILD):
	mkdir -p $(BUILD)

ifneq ($(CALIBRATION)$(RIG),)
$(BUILD)/bp_servo_config.h: $(CALIBRATION) $(BUILD)/flags.txt | $(BUILD)
	$(PYTHON) -m ballplate.simulated.avr servo-header $(CALIBRATION) $(if $(RIG),--rig $(RIG)) -o $@
CONFIG_HEADER := $(BUILD)/bp_servo_config.h
endif

# the flags are part of the build: a different BAUD or CALIBRATION rebuilds
$(BUILD)/flags.txt: FORCE | $(BUILD)
	@echo '$(FW_CFLAGS) $(CALIBRATION) $(RIG)' | cmp -s - $@ || echo '$(FW_CFLAGS) $(CALIBRATION) $(RIG)' > $@
.PHONY: FORCE
FORCE:

$(BUILD)/ballplate.elf: $(FW_SOURCES) $(FW_HEADERS) $(CONFIG_HEADER) $(BUILD)/flags.txt | $(BUILD)
	$(AVR_CC) $(FW_CFLAGS) $(FW_SOURCES) $(FW_LDFLAGS) -o $@

$(BUILD)/ballplate.hex: $(BUILD)/ballplate.elf
	$(AVR_OBJCOPY) -O ihex -R .eeprom $< $@

# flash = .text + .data (the initial values of .data live in flash), RAM = .data + .bss
size: $(BUILD)/ballplate.elf
	@$(AVR_SIZE) $<
	@$(AVR_SIZE) -A $< | awk -v fb=$(FLASH_BUDGET) -v rb=$(RAM_BUDGET) \
	  '$$1==".text"{t=$$2} $$1==".data"{d=$$2} $$1==".bss"{b=$$2} \
	   END{printf "flash %d of %d bytes, RAM %d of %d bytes (static; the stack uses the rest)\n", t+d, fb, d+b, rb; \
	       if (t+d>fb || d+b>rb) {print "over the size budget"; exit 1}}'

harness: $(BUILD)/bp_simavr

$(BUILD)/bp_simavr: harness/bp_simavr.c | $(BUILD)
	$(CC) $(HARNESS_CFLAGS) $< -o $@ $(HARNESS_LIBS)

flash: $(BUILD)/ballplate.hex
	avrdude -p $(MCU) -c $(PROGRAMMER) -P $(PORT) -b $(UPLOAD_BAUD) -D -U flash:w:$<:i

clean:
	rm -rf $(BUILD)

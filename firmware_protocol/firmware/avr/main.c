/* ballplate firmware for a bare ATmega328P (Arduino Uno/Nano board, no Arduino core). */
#include "bp_avr.h"

int main(void)
{
    bp_avr_setup();
    for (;;)
        bp_avr_poll();
}

// A host stand-in for the few Arduino APIs fusionnav_base.ino uses, so that the sketch itself
// can be compiled with g++ and tested over a pseudo-terminal (tests/test_robot_serial.py).
// Serial is stdin/stdout; pin writes are reported on stderr as "pin <n> <value>" lines.
#pragma once

#include <math.h>
#include <stddef.h>
#include <stdint.h>

#define HIGH 1
#define LOW 0
#define OUTPUT 1

void pinMode(uint8_t pin, uint8_t mode);
void digitalWrite(uint8_t pin, uint8_t value);
void analogWrite(uint8_t pin, int value);
unsigned long millis();

class HostSerial {
 public:
  void begin(long baud);
  int available();
  int read();
  void print(const char* text);
  void print(char c);
  void print(int value);
  void print(long value);
  void print(double value);
  template <typename T>
  void println(T value) {
    print(value);
    print("\r\n");
  }
};

extern HostSerial Serial;

// Runs fusionnav_base.ino on a host: setup() once, then loop() until stdin closes.
// Build: g++ -std=c++17 -I firmware/host firmware/host/host_main.cpp -x c++ firmware/fusionnav_base/fusionnav_base.ino
#include <Arduino.h>

#include <errno.h>
#include <fcntl.h>
#include <stdio.h>
#include <time.h>
#include <unistd.h>

HostSerial Serial;

static unsigned char inputBuffer[256];
static int inputLength = 0;
static int inputStart = 0;
static bool inputClosed = false;

void setup();
void loop();

void pinMode(uint8_t, uint8_t) {}
void digitalWrite(uint8_t pin, uint8_t value) { fprintf(stderr, "pin %d %d\n", pin, value); }
void analogWrite(uint8_t pin, int value) { fprintf(stderr, "pin %d %d\n", pin, value); }

unsigned long millis() {
  struct timespec now;
  clock_gettime(CLOCK_MONOTONIC, &now);
  return (unsigned long)(now.tv_sec * 1000UL + now.tv_nsec / 1000000UL);
}

void HostSerial::begin(long) { fcntl(0, F_SETFL, fcntl(0, F_GETFL) | O_NONBLOCK); }

int HostSerial::available() {
  if (inputStart == inputLength && !inputClosed) {
    ssize_t got = ::read(0, inputBuffer, sizeof(inputBuffer));
    if (got > 0) {
      inputStart = 0;
      inputLength = (int)got;
    } else if (got == 0 || (errno != EAGAIN && errno != EWOULDBLOCK && errno != EINTR)) {
      inputClosed = true;
    }
  }
  return inputLength - inputStart;
}

int HostSerial::read() { return available() > 0 ? inputBuffer[inputStart++] : -1; }

static void emit(const char* text) {
  fputs(text, stdout);
  fflush(stdout);
}
void HostSerial::print(const char* text) { emit(text); }
void HostSerial::print(char c) {
  char text[2] = {c, '\0'};
  emit(text);
}
void HostSerial::print(int value) { print((long)value); }
void HostSerial::print(long value) {
  char text[24];
  snprintf(text, sizeof(text), "%ld", value);
  emit(text);
}
void HostSerial::print(double value) {  // Arduino prints floats with two decimals
  char text[32];
  snprintf(text, sizeof(text), "%.2f", value);
  emit(text);
}

int main() {
  setup();
  while (!inputClosed) {
    loop();
    usleep(200);
  }
  return 0;
}

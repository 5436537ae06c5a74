// fusionnav base firmware: wheel velocities from the host over serial, protocol v1 (../PROTOCOL.md).
//
// Drives two DC motors through an H-bridge with one PWM pin and two direction pins per motor
// (L298N, TB6612FNG and most motor shields wire up this way). Open loop: PWM is proportional
// to the commanded wheel angular velocity, full PWM = MAX_WHEEL_RADPS; measure your motors'
// no-load speed at your battery voltage and set it below.
//
// Safety, kept here and not trusted to the host: the motors are stopped at boot, on any
// rejected line, and whenever no accepted V line has arrived for COMMAND_TIMEOUT_MS.

#include <Arduino.h>
#include <math.h>
#include <stdlib.h>
#include <string.h>

const uint8_t LEFT_PWM_PIN = 5;
const uint8_t LEFT_IN1_PIN = 7;
const uint8_t LEFT_IN2_PIN = 8;
const uint8_t RIGHT_PWM_PIN = 6;
const uint8_t RIGHT_IN1_PIN = 9;
const uint8_t RIGHT_IN2_PIN = 10;

const float MAX_WHEEL_RADPS = 12.0;            // wheel speed at full PWM, rad/s
const unsigned long COMMAND_TIMEOUT_MS = 500;  // stop when commands stop arriving
const uint8_t MAX_LINE = 47;                   // characters before the newline
const int PROTOCOL_VERSION = 1;

char line[MAX_LINE + 1];
uint8_t lineLength = 0;
bool lineTooLong = false;
bool driving = false;
unsigned long lastDriveMs = 0;

void setMotor(uint8_t pwmPin, uint8_t in1Pin, uint8_t in2Pin, float wheelRadps) {
  long pwm = lround(fabs(wheelRadps) / MAX_WHEEL_RADPS * 255.0);
  if (pwm > 255) pwm = 255;
  digitalWrite(in1Pin, wheelRadps > 0 ? HIGH : LOW);
  digitalWrite(in2Pin, wheelRadps < 0 ? HIGH : LOW);
  analogWrite(pwmPin, (int)pwm);
}

void drive(float leftRadps, float rightRadps) {
  setMotor(LEFT_PWM_PIN, LEFT_IN1_PIN, LEFT_IN2_PIN, leftRadps);
  setMotor(RIGHT_PWM_PIN, RIGHT_IN1_PIN, RIGHT_IN2_PIN, rightRadps);
  driving = leftRadps != 0 || rightRadps != 0;
}

void stopMotors() { drive(0, 0); }

void reply(char kind, long seq) {
  Serial.print(kind);
  Serial.print(' ');
  Serial.println(seq);
}

void reject(const char* seqText, const char* reason) {
  stopMotors();
  Serial.print("E ");
  Serial.print(seqText);
  Serial.print(' ');
  Serial.println(reason);
}

// A decimal number filling the whole token, or false.
bool parseNumber(const char* token, float* value) {
  char* end;
  double parsed = strtod(token, &end);
  if (end == token || *end != '\0' || parsed != parsed) return false;
  *value = (float)parsed;
  return true;
}

bool parseSeq(const char* token, long* seq) {
  char* end;
  long parsed = strtol(token, &end, 10);
  if (end == token || *end != '\0' || token[0] == '-' || token[0] == '+' || parsed > 65535) return false;
  *seq = parsed;
  return true;
}

void handleLine(char* text) {
  char* verb = strtok(text, " ");
  char* seqText = strtok(NULL, " ");
  long seq;
  if (verb == NULL || seqText == NULL || strlen(verb) != 1 || !parseSeq(seqText, &seq)) {
    reject("-", "syntax");
    return;
  }
  char* first = strtok(NULL, " ");
  char* second = strtok(NULL, " ");
  char* extra = strtok(NULL, " ");
  if (verb[0] == 'H' && first == NULL) {
    reply('A', seq);
  } else if (verb[0] == 'S' && first == NULL) {
    stopMotors();
    reply('A', seq);
  } else if (verb[0] == 'V' && second != NULL && extra == NULL) {
    float left, right;
    if (!parseNumber(first, &left) || !parseNumber(second, &right)) {
      reject(seqText, "syntax");
    } else if (fabs(left) > MAX_WHEEL_RADPS || fabs(right) > MAX_WHEEL_RADPS) {
      reject(seqText, "range");
    } else {
      drive(left, right);
      lastDriveMs = millis();
      reply('A', seq);
    }
  } else {
    reject(seqText, "syntax");
  }
}

void setup() {
  const uint8_t pins[] = {LEFT_PWM_PIN, LEFT_IN1_PIN, LEFT_IN2_PIN, RIGHT_PWM_PIN, RIGHT_IN1_PIN, RIGHT_IN2_PIN};
  for (uint8_t i = 0; i < sizeof(pins); i++) pinMode(pins[i], OUTPUT);
  stopMotors();
  Serial.begin(115200);
  Serial.print("READY fusionnav-base ");
  Serial.print(PROTOCOL_VERSION);
  Serial.print(' ');
  Serial.println(MAX_WHEEL_RADPS);
}

void loop() {
  while (Serial.available() > 0) {
    char c = (char)Serial.read();
    if (c == '\r') continue;
    if (c == '\n') {
      if (lineTooLong) {
        reject("-", "toolong");
      } else if (lineLength > 0) {
        line[lineLength] = '\0';
        handleLine(line);
      }
      lineLength = 0;
      lineTooLong = false;
    } else if (lineLength < MAX_LINE) {
      line[lineLength++] = c;
    } else {
      lineTooLong = true;
    }
  }
  if (driving && millis() - lastDriveMs > COMMAND_TIMEOUT_MS) {
    stopMotors();
    Serial.println("T");
  }
}

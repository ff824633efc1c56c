/*
 * Baseline for the Rust round trip in harness/benches/realtime_jitter.rs: one frame out
 * through one raw CAN socket on vcan0, echoed by a second socket on another thread, back
 * through the first; the same frame, ids and count. Prints p50, p99 and max in µs.
 */
#define _GNU_SOURCE
#include <linux/can.h>
#include <linux/can/raw.h>
#include <net/if.h>
#include <pthread.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/ioctl.h>
#include <sys/socket.h>
#include <time.h>
#include <unistd.h>

#define ROUND_TRIPS 5000

static int open_can(const char *name) {
    int s = socket(PF_CAN, SOCK_RAW, CAN_RAW);
    if (s < 0) { perror("socket"); exit(2); }
    struct ifreq ifr;
    memset(&ifr, 0, sizeof ifr);
    strncpy(ifr.ifr_name, name, IFNAMSIZ - 1);
    if (ioctl(s, SIOCGIFINDEX, &ifr) < 0) { perror(name); exit(2); }
    struct sockaddr_can addr = {.can_family = AF_CAN, .can_ifindex = ifr.ifr_ifindex};
    if (bind(s, (struct sockaddr *)&addr, sizeof addr) < 0) { perror("bind"); exit(2); }
    return s;
}

static void *echo(void *arg) {
    int s = *(int *)arg;
    struct can_frame frame;
    for (int i = 0; i < ROUND_TRIPS; i++) {
        if (read(s, &frame, sizeof frame) != sizeof frame) { perror("echo read"); exit(2); }
        frame.can_id = 0x581;
        if (write(s, &frame, sizeof frame) != sizeof frame) { perror("echo write"); exit(2); }
    }
    return NULL;
}

static double now_us(void) {
    struct timespec t;
    clock_gettime(CLOCK_MONOTONIC, &t);
    return t.tv_sec * 1e6 + t.tv_nsec / 1e3;
}

static int compare(const void *a, const void *b) {
    double x = *(const double *)a, y = *(const double *)b;
    return (x > y) - (x < y);
}

int main(void) {
    int a = open_can("vcan0"), b = open_can("vcan0");
    pthread_t echoer;
    pthread_create(&echoer, NULL, echo, &b);
    static double times[ROUND_TRIPS];
    struct can_frame request = {.can_id = 0x601, .can_dlc = 8, .data = {0x40, 0x41, 0x60, 0, 0, 0, 0, 0}};
    for (int i = 0; i < ROUND_TRIPS; i++) {
        double sent = now_us();
        if (write(a, &request, sizeof request) != sizeof request) { perror("write"); return 2; }
        struct can_frame reply;
        do {
            if (read(a, &reply, sizeof reply) != sizeof reply) { perror("read"); return 2; }
        } while (reply.can_id != 0x581);
        times[i] = now_us() - sent;
    }
    pthread_join(echoer, NULL);
    qsort(times, ROUND_TRIPS, sizeof times[0], compare);
    printf("  round trip, C raw sockets, %d frames: p50 %.1f µs  p99 %.1f µs  max %.1f µs\n", ROUND_TRIPS,
           times[(ROUND_TRIPS - 1) / 2], times[(int)((ROUND_TRIPS - 1) * 0.99)], times[ROUND_TRIPS - 1]);
    return 0;
}

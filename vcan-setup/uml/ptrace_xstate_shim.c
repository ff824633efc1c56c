/*
 * LD_PRELOAD shim for User-mode Linux on CPUs whose XSTATE register set is larger than the
 * buffer UML passes (AMX: 11,008 bytes against UML 6.1's 2,696). Without it every boot dies
 * with "ptrace set fp regs failed, errno = 14" (see ../../../shared/design/vcan-vm.md).
 *
 * PTRACE_GETREGSET / PTRACE_SETREGSET with NT_X86_XSTATE and a short iovec go through a
 * full-size shadow buffer kept per caller buffer: GET fills the shadow and copies the prefix
 * the caller asked for; SET copies the caller's prefix over the shadow's last full image and
 * sets that, so the state beyond the prefix (AMX tiles) is written back as the kernel gave it.
 * Every other call, and every call on a CPU without the larger state, passes through.
 */
#define _GNU_SOURCE
#include <dlfcn.h>
#include <elf.h>
#include <errno.h>
#include <pthread.h>
#include <stdarg.h>
#include <stdint.h>
#include <stdlib.h>
#include <string.h>
#include <sys/ptrace.h>
#include <sys/types.h>
#include <sys/uio.h>

#ifndef NT_X86_XSTATE
#define NT_X86_XSTATE 0x202
#endif

#define MAX_SHADOWS 64
#define PROBE_SIZE (64 * 1024)

typedef long (*ptrace_fn)(int, pid_t, void *, void *);

struct shadow {
    void *caller_buffer;
    unsigned char *image;
    int filled;
};

static struct shadow shadows[MAX_SHADOWS];
static size_t full_size; /* 0 until probed */
static pthread_mutex_t lock = PTHREAD_MUTEX_INITIALIZER;

static ptrace_fn real_ptrace(void) {
    static ptrace_fn real;
    if (!real) real = (ptrace_fn)dlsym(RTLD_NEXT, "ptrace");
    return real;
}

/* The kernel's XSTATE size for this tracee, found once with a GETREGSET into a large buffer. */
static size_t probe_size(pid_t pid) {
    if (full_size) return full_size;
    unsigned char *probe = malloc(PROBE_SIZE);
    if (!probe) return 0;
    struct iovec iov = {probe, PROBE_SIZE};
    if (real_ptrace()(PTRACE_GETREGSET, pid, (void *)NT_X86_XSTATE, &iov) == 0) full_size = iov.iov_len;
    free(probe);
    return full_size;
}

static struct shadow *shadow_for(void *caller_buffer) {
    struct shadow *free_slot = NULL;
    for (int i = 0; i < MAX_SHADOWS; i++) {
        if (shadows[i].caller_buffer == caller_buffer) return &shadows[i];
        if (!shadows[i].caller_buffer && !free_slot) free_slot = &shadows[i];
    }
    if (!free_slot) free_slot = &shadows[((uintptr_t)caller_buffer >> 4) % MAX_SHADOWS];
    free(free_slot->image);
    free_slot->caller_buffer = caller_buffer;
    free_slot->image = calloc(1, full_size);
    free_slot->filled = 0;
    return free_slot->image ? free_slot : NULL;
}

long ptrace(enum __ptrace_request request, ...) {
    va_list args;
    va_start(args, request);
    pid_t pid = va_arg(args, pid_t);
    void *addr = va_arg(args, void *);
    void *data = va_arg(args, void *);
    va_end(args);

    int regset = request == PTRACE_GETREGSET || request == PTRACE_SETREGSET;
    if (!regset || (uintptr_t)addr != NT_X86_XSTATE || !data) return real_ptrace()(request, pid, addr, data);
    struct iovec *caller = data;
    pthread_mutex_lock(&lock);
    size_t size = probe_size(pid);
    if (!size || caller->iov_len >= size) {
        pthread_mutex_unlock(&lock);
        return real_ptrace()(request, pid, addr, data);
    }
    struct shadow *shadow = shadow_for(caller->iov_base);
    if (!shadow) {
        pthread_mutex_unlock(&lock);
        errno = ENOMEM;
        return -1;
    }
    struct iovec full = {shadow->image, size};
    long result;
    if (request == PTRACE_GETREGSET) {
        result = real_ptrace()(PTRACE_GETREGSET, pid, addr, &full);
        if (result == 0) {
            shadow->filled = 1;
            size_t copied = full.iov_len < caller->iov_len ? full.iov_len : caller->iov_len;
            memcpy(caller->iov_base, shadow->image, copied);
            caller->iov_len = copied;
        }
    } else {
        if (!shadow->filled) {
            /* No image yet: start from the tracee's current state. */
            struct iovec current = {shadow->image, size};
            if (real_ptrace()(PTRACE_GETREGSET, pid, addr, &current) == 0) shadow->filled = 1;
        }
        memcpy(shadow->image, caller->iov_base, caller->iov_len);
        result = real_ptrace()(PTRACE_SETREGSET, pid, addr, &full);
    }
    pthread_mutex_unlock(&lock);
    return result;
}

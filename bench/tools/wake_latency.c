// The cost of one futex wake-up between two processes, by where the woken one runs: on the
// waker's own CPU, on another CPU that sits idle (on a VM: its vCPU halted), or on another CPU
// kept busy by a nice-19 spinner. A round trip is two wake-ups (and two sleeps).
//
//   cc -O2 -o /tmp/wake_latency bench/tools/wake_latency.c && /tmp/wake_latency
//
// Needs two CPUs. docs/BENCHMARKS.md ("Lockstep on a VM's halted vCPUs") has what it measured.
#define _GNU_SOURCE
#include <linux/futex.h>
#include <sched.h>
#include <signal.h>
#include <stdatomic.h>
#include <stdio.h>
#include <sys/mman.h>
#include <sys/resource.h>
#include <sys/syscall.h>
#include <sys/wait.h>
#include <time.h>
#include <unistd.h>

static long fx(atomic_uint *w, int op, unsigned v) { return syscall(SYS_futex, w, op, v, NULL, NULL, 0); }
static double now(void) {
  struct timespec t;
  clock_gettime(CLOCK_MONOTONIC, &t);
  return t.tv_sec + t.tv_nsec * 1e-9;
}
static void pin(int cpu) {
  cpu_set_t s;
  CPU_ZERO(&s);
  CPU_SET(cpu, &s);
  sched_setaffinity(0, sizeof s, &s);
}
static pid_t spinner(int cpu) {
  pid_t p = fork();
  if (p == 0) {
    pin(cpu);
    setpriority(PRIO_PROCESS, 0, 19);
    for (;;) __builtin_ia32_pause();
  }
  return p;
}

// Round trips between a process on CPU 0 and one on `other`, in microseconds each.
static double round_trip(int other, int busy) {
  const unsigned n = 5000;
  atomic_uint *w = mmap(0, 4096, PROT_READ | PROT_WRITE, MAP_SHARED | MAP_ANONYMOUS, -1, 0);
  pid_t s0 = busy ? spinner(0) : 0, s1 = busy ? spinner(other) : 0;
  pid_t peer = fork();
  if (peer == 0) {
    pin(other);
    for (unsigned i = 0; i < n; i++) {
      unsigned v;
      while ((v = atomic_load(&w[0])) != 2 * i + 1) fx(&w[0], FUTEX_WAIT, v);
      atomic_store(&w[1], 2 * i + 2);
      fx(&w[1], FUTEX_WAKE, 1);
    }
    _exit(0);
  }
  pin(0);
  usleep(10000);
  double t0 = now();
  for (unsigned i = 0; i < n; i++) {
    atomic_store(&w[0], 2 * i + 1);
    fx(&w[0], FUTEX_WAKE, 1);
    unsigned v;
    while ((v = atomic_load(&w[1])) != 2 * i + 2) fx(&w[1], FUTEX_WAIT, v);
  }
  double t = now() - t0;
  waitpid(peer, NULL, 0);
  if (s0) kill(s0, SIGKILL), waitpid(s0, NULL, 0);
  if (s1) kill(s1, SIGKILL), waitpid(s1, NULL, 0);
  munmap(w, 4096);
  return t / n * 1e6;
}

int main(void) {
  printf("same CPU:                        %7.2f us per round trip\n", round_trip(0, 0));
  printf("other CPU, idle between wakes:   %7.2f us per round trip\n", round_trip(1, 0));
  printf("other CPU, both kept busy:       %7.2f us per round trip\n", round_trip(1, 1));
  return 0;
}

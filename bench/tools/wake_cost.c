// The CPU a periodic wake-up costs the woken task, by how the sleepers share their instants: N
// sleepers (processes, or threads with -t) each wake every P us on absolute deadlines
// (clock_nanosleep TIMER_ABSTIME), their phases spread over the period in N/G instants of G
// sleepers each (-g G); each wake-up touches K pages of its own (-k K). Every sleeper reads its
// own schedstat (time on a CPU) around the run; printed: wake-ups a second and CPU per wake-up.
// SCHED_FIFO 80 unless -o; -c pins sleeper i to CPU i mod 2.
//
//   cc -O2 -o /tmp/wake_cost bench/tools/wake_cost.c -lpthread
//   /tmp/wake_cost -n 50 -p 5000 -s 4          # each sleeper its own instant
//   /tmp/wake_cost -n 50 -p 5000 -s 4 -g 10    # ten sleepers an instant
//
// docs/BENCHMARKS.md ("Capacity", "Shared wake-up instants") has what it measured.
#define _GNU_SOURCE
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>
#include <unistd.h>
#include <sched.h>
#include <pthread.h>
#include <sys/wait.h>
#include <sys/mman.h>
#include <sys/syscall.h>

static int N = 50, K = 0, G = 1, threads = 0, fifo = 1, secs = 5, pin = 0;
static long P = 5000000;
static unsigned long long start_ns;
static volatile unsigned long long *results; // per worker: wakes, run_ns

static unsigned long long now_ns(void) { struct timespec t; clock_gettime(CLOCK_MONOTONIC, &t); return t.tv_sec*1000000000ULL + t.tv_nsec; }
static unsigned long long self_run_ns(void) {
  char p[64]; snprintf(p, sizeof p, "/proc/self/task/%ld/schedstat", syscall(SYS_gettid));
  FILE *f = fopen(p, "r"); unsigned long long a = 0; if (f) { if (fscanf(f, "%llu", &a) != 1) a = 0; fclose(f); } return a; }
static void busy(unsigned long long *b, unsigned long long *all) {
  FILE *f = fopen("/proc/stat", "r"); unsigned long long v[10] = {0};
  if (fscanf(f, "cpu %llu %llu %llu %llu %llu %llu %llu %llu", &v[0],&v[1],&v[2],&v[3],&v[4],&v[5],&v[6],&v[7]) < 8) {}
  fclose(f); *b = v[0]+v[1]+v[2]+v[5]+v[6]+v[7]; *all = *b + v[3] + v[4]; }

static void *worker(void *arg) {
  long i = (long)arg;
  if (pin) { cpu_set_t cs; CPU_ZERO(&cs); CPU_SET(i % 2, &cs); sched_setaffinity(0, sizeof cs, &cs); }
  if (fifo) { struct sched_param sp = { .sched_priority = 80 }; sched_setscheduler(0, SCHED_FIFO, &sp); }
  volatile char *buf = NULL; if (K) { buf = mmap(NULL, (size_t)K*4096, PROT_READ|PROT_WRITE, MAP_PRIVATE|MAP_ANONYMOUS|MAP_POPULATE, -1, 0); }
  long groups = N / G; long phase = P * (i % groups) / groups;
  unsigned long long t0 = 0, wakes = 0, r0 = 0;
  unsigned long long end = start_ns + (unsigned long long)secs * 1000000000ULL;
  for (unsigned long long k = 1;; k++) {
    unsigned long long d = start_ns + phase + k * P; if (d >= end) break;
    struct timespec ts = { d / 1000000000ULL, d % 1000000000ULL };
    clock_nanosleep(CLOCK_MONOTONIC, TIMER_ABSTIME, &ts, NULL);
    if (k == 10) { r0 = self_run_ns(); t0 = k; }
    for (int j = 0; j < K; j++) buf[(size_t)j*4096] += 1;
    if (k > 10) wakes++;
  }
  unsigned long long r1 = self_run_ns();
  (void)t0; results[2*i] = wakes; results[2*i+1] = r1 - r0;
  return NULL;
}

int main(int argc, char **argv) {
  int c; while ((c = getopt(argc, argv, "n:k:g:tp:s:oc")) != -1) switch (c) {
    case 'n': N = atoi(optarg); break; case 'k': K = atoi(optarg); break; case 'g': G = atoi(optarg); break;
    case 't': threads = 1; break; case 'p': P = atol(optarg) * 1000; break; case 's': secs = atoi(optarg); break;
    case 'o': fifo = 0; break; case 'c': pin = 1; break; }
  results = mmap(NULL, 16 * (size_t)N, PROT_READ|PROT_WRITE, MAP_SHARED|MAP_ANONYMOUS, -1, 0);
  start_ns = now_ns() + 200000000ULL;
  unsigned long long b0, a0, b1, a1; busy(&b0, &a0);
  if (threads) { pthread_t *t = calloc(N, sizeof *t); for (long i = 0; i < N; i++) pthread_create(&t[i], NULL, worker, (void*)i); for (int i = 0; i < N; i++) pthread_join(t[i], NULL); }
  else { for (long i = 0; i < N; i++) if (fork() == 0) { worker((void*)i); _exit(0); } while (wait(NULL) > 0) {} }
  busy(&b1, &a1);
  unsigned long long w = 0, r = 0; for (int i = 0; i < N; i++) { w += results[2*i]; r += results[2*i+1]; }
  double hz = sysconf(_SC_CLK_TCK);
  double busy_s = (b1 - b0) / hz, all_s = (a1 - a0) / hz;
  printf("n=%d %s k=%d g=%d period=%ldus fifo=%d pin=%d: wakes/s %.0f, task CPU/wake %.1f us, machine busy %.2f of %.2f cpu-s -> %.1f us/wake\n",
    N, threads ? "threads" : "procs", K, G, P/1000, fifo, pin, w / (double)secs, r / 1e3 / w, busy_s, all_s, busy_s * 1e6 / w);
  return 0;
}

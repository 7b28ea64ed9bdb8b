/* Which vector-extension families that `gcc -march=native` turns on does this machine really run?
 *
 * A CPU can advertise an extension through CPUID while the OS or hypervisor leaves its register
 * state disabled (AMX inside many VMs): the first such instruction then dies with SIGILL. For
 * each family this program asks the OS (XCR0 via xgetbv, and Linux's arch_prctl permission for
 * AMX tile data) and then executes one instruction of the family in a forked child. It prints one
 * line per family, "<family> ok" or "<family> off <reason>"; scripts/build_llama.py turns the
 * "off" families into -mno-* flags. Built with -march=native, so families the compiler does not
 * enable are not tested (they are not emitted either).
 */
#include <signal.h>
#include <stdint.h>
#include <stdio.h>
#include <string.h>
#include <sys/syscall.h>
#include <sys/wait.h>
#include <unistd.h>

static uint64_t xcr0(void) {
  uint32_t eax, ebx, ecx, edx;
  __asm__ volatile("cpuid" : "=a"(eax), "=b"(ebx), "=c"(ecx), "=d"(edx) : "a"(1), "c"(0));
  if (!(ecx & (1u << 27))) return 0; /* no OSXSAVE: the OS enabled no extended state */
  uint32_t lo, hi;
  __asm__ volatile("xgetbv" : "=a"(lo), "=d"(hi) : "c"(0));
  return ((uint64_t)hi << 32) | lo;
}

#if defined(__AVX2__)
static void run_avx2(void) { __asm__ volatile("vpxor %%ymm0, %%ymm0, %%ymm0" ::: "xmm0"); }
#endif
#if defined(__AVX512F__)
static void run_avx512(void) { __asm__ volatile("vpxord %%zmm1, %%zmm1, %%zmm1" ::: "xmm1"); }
#endif
#if defined(__AMX_TILE__)
/* The instructions ggml's AMX kernels use: a tile load, the int8 and bf16 dot products. */
static void run_amx(void) {
  unsigned char cfg[64];
  static unsigned char buf[1024] __attribute__((aligned(64)));
  memset(cfg, 0, sizeof cfg);
  cfg[0] = 1; /* palette 1; tiles 0-2: 16 rows of 64 bytes */
  for (int t = 0; t < 3; t++) { cfg[16 + 2 * t] = 64; cfg[48 + t] = 16; }
  __asm__ volatile("ldtilecfg %0" ::"m"(cfg));
  __asm__ volatile("tilezero %%tmm0" ::);
  __asm__ volatile("tileloadd (%0,%1,1), %%tmm1" ::"r"(buf), "r"((long)64));
  __asm__ volatile("tileloadd (%0,%1,1), %%tmm2" ::"r"(buf), "r"((long)64));
#if defined(__AMX_INT8__)
  __asm__ volatile("tdpbssd %%tmm2, %%tmm1, %%tmm0" ::);
#endif
#if defined(__AMX_BF16__)
  __asm__ volatile("tdpbf16ps %%tmm2, %%tmm1, %%tmm0" ::);
#endif
  __asm__ volatile("tilestored %%tmm0, (%0,%1,1)" ::"r"(buf), "r"((long)64));
  __asm__ volatile("tilerelease" ::);
}
#endif

/* Run fn in a child; report how it ended. */
static void check(const char *family, void (*fn)(void), int os_ok, const char *os_reason) {
  if (!os_ok) { printf("%s off %s\n", family, os_reason); return; }
  fflush(stdout);
  pid_t pid = fork();
  if (pid == 0) { fn(); _exit(0); }
  int status = 0;
  waitpid(pid, &status, 0);
  if (WIFSIGNALED(status))
    printf("%s off executing it raised %s\n", family, strsignal(WTERMSIG(status)));
  else
    printf("%s ok\n", family);
}

int main(void) {
  uint64_t x = xcr0();
  (void)x;
#if defined(__AVX2__)
  check("avx2", run_avx2, (x & 0x6) == 0x6, "the OS has not enabled the AVX state (XCR0)");
#endif
#if defined(__AVX512F__)
  check("avx512", run_avx512, (x & 0xe6) == 0xe6, "the OS has not enabled the AVX-512 state (XCR0)");
#endif
#if defined(__AMX_TILE__)
  int amx_os = (x & 0x60000) == 0x60000;
  const char *why = "the OS or hypervisor has not enabled the AMX tile state (XCR0 bits 17-18)";
#if defined(__linux__)
  /* Linux hands out AMX tile data per process on request (ARCH_REQ_XCOMP_PERM, XTILEDATA). */
  if (amx_os && syscall(SYS_arch_prctl, 0x1023, 18) != 0) {
    amx_os = 0;
    why = "Linux refused AMX tile data (arch_prctl ARCH_REQ_XCOMP_PERM)";
  }
#endif
  check("amx", run_amx, amx_os, why);
#endif
  return 0;
}

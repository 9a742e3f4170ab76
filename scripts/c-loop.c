// Plain C 1 kHz loop like the controller's: absolute deadlines, timer slack 1 ns, SCHED_FIFO,
// sleep to 200 us before the deadline then spin; counts wakes later than the next deadline.
#define _GNU_SOURCE
#include <stdio.h>
#include <time.h>
#include <sched.h>
#include <sys/prctl.h>
#include <sys/mman.h>
#include <stdint.h>
static int64_t ns(struct timespec t){return (int64_t)t.tv_sec*1000000000LL+t.tv_nsec;}
static struct timespec ts(int64_t n){struct timespec t={n/1000000000LL,n%1000000000LL};return t;}
int main(){
  prctl(PR_SET_TIMERSLACK,1); struct sched_param p={.sched_priority=50};
  int fifo=sched_setscheduler(0,SCHED_FIFO,&p)==0; mlockall(MCL_CURRENT|MCL_FUTURE);
  struct timespec now; clock_gettime(CLOCK_MONOTONIC,&now);
  int64_t period=1000000, next=ns(now)+period, margin=200000; long over=0, n=10000; int64_t maxlate=0;
  static int64_t late[10000];
  for(long i=0;i<n;i++){
    struct timespec w=ts(next-margin); clock_nanosleep(CLOCK_MONOTONIC,TIMER_ABSTIME,&w,NULL);
    do clock_gettime(CLOCK_MONOTONIC,&now); while(ns(now)<next);
    int64_t l=ns(now)-next; late[i]=l; if(l>maxlate)maxlate=l;
    if(ns(now)>=next+period) over++;
    next+=period;
  }
  // p99, p999
  for(long i=1;i<n;i++){int64_t x=late[i];long j=i-1;while(j>=0&&late[j]>x){late[j+1]=late[j];j--;}late[j+1]=x;}
  printf("{\"c_loop\":true,\"sched_fifo\":%d,\"cycles\":%ld,\"overruns\":%ld,\"p50_us\":%.1f,\"p99_us\":%.1f,\"p999_us\":%.1f,\"max_us\":%.1f}\n",
    fifo,n,over,late[n/2]/1e3,late[n*99/100]/1e3,late[n*999/1000]/1e3,maxlate/1e3);
}

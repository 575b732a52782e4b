// eventkg-loadgen: the Go peer of `eventkg bench load` (bench/load.py), for one level.
//
// The same closed loop as bench/harness.closed_loop_async: `-clients` workers, each on its own
// keep-alive connection, each sending its next request when the last is answered, cycling through
// the request bodies (one JSON document per line of `-bodies`, starting at `-offset`) until
// `-max-requests` or `-seconds`; a worker answered 503/429 waits its Retry-After (`-retry-after`).
// It prints one JSON object: the raw latencies, so that the Python side computes the percentiles
// the same way for both generators, the answers by status and this process's own CPU seconds.
// Why a peer: the Python generator shares the service's two cores and spends 1.6-3 ms of CPU per
// answer itself (docs/benchmarks.md); this one spends a small fraction of that.
package main

import (
	"bufio"
	"bytes"
	"encoding/json"
	"errors"
	"flag"
	"fmt"
	"io"
	"net"
	"net/http"
	"os"
	"strconv"
	"sync"
	"sync/atomic"
	"syscall"
	"time"
)

type result struct {
	Clients          int            `json:"clients"`
	Seconds          float64        `json:"seconds"`
	Completed        int            `json:"completed"`
	Errors           int            `json:"errors"`
	LatenciesMs      []float64      `json:"latencies_ms"`
	ErrorLatenciesMs []float64      `json:"error_latencies_ms"`
	Codes            map[string]int `json:"codes"`
	CPUSeconds       float64        `json:"cpu_s"`
}

type worker struct {
	completed, errors int
	latencies, failed []float64
	codes             map[string]int
}

func cpuSeconds() float64 {
	var ru syscall.Rusage
	if err := syscall.Getrusage(syscall.RUSAGE_SELF, &ru); err != nil {
		return 0
	}
	return float64(ru.Utime.Sec+ru.Stime.Sec) + float64(ru.Utime.Usec+ru.Stime.Usec)/1e6
}

func readBodies(path string) ([][]byte, error) {
	f, err := os.Open(path)
	if err != nil {
		return nil, err
	}
	defer f.Close()
	var bodies [][]byte
	scanner := bufio.NewScanner(f)
	scanner.Buffer(make([]byte, 1<<20), 1<<24)
	for line := 1; scanner.Scan(); line++ {
		text := bytes.TrimSpace(scanner.Bytes())
		if len(text) == 0 {
			continue
		}
		if !json.Valid(text) {
			return nil, fmt.Errorf("%s line %d: not a JSON document", path, line)
		}
		bodies = append(bodies, append([]byte(nil), text...))
	}
	if err := scanner.Err(); err != nil {
		return nil, err
	}
	if len(bodies) == 0 {
		return nil, fmt.Errorf("%s: no request bodies", path)
	}
	return bodies, nil
}

// errorName names a failed request the way the Python side names its exception: by kind.
func errorName(err error) string {
	var netErr net.Error
	if errors.As(err, &netErr) && netErr.Timeout() {
		return "Timeout"
	}
	if errors.Is(err, syscall.ECONNREFUSED) {
		return "ConnectError"
	}
	return "RequestError"
}

// pause is how long a well-behaved client waits after this answer (its Retry-After), else 0.
func pause(resp *http.Response) time.Duration {
	if resp.StatusCode != http.StatusTooManyRequests && resp.StatusCode != http.StatusServiceUnavailable {
		return 0
	}
	seconds, err := strconv.ParseFloat(resp.Header.Get("Retry-After"), 64)
	if err != nil || seconds <= 0 {
		return 0
	}
	return time.Duration(seconds * float64(time.Second))
}

func main() {
	base := flag.String("url", "", "the service's base URL")
	path := flag.String("path", "/v1/retrieve", "the operation to POST to")
	bodiesPath := flag.String("bodies", "", "file of request bodies, one JSON document per line")
	offset := flag.Int("offset", 0, "index of the first body sent")
	clients := flag.Int("clients", 1, "concurrent clients")
	seconds := flag.Float64("seconds", 10, "seconds of load")
	maxRequests := flag.Int64("max-requests", 10_000_000, "most requests")
	timeout := flag.Float64("timeout", 30, "seconds per request before it is an error")
	apiKey := flag.String("api-key", "", "X-API-Key to send")
	retryAfter := flag.Bool("retry-after", true, "a client answered 503/429 waits its Retry-After")
	flag.Parse()
	if *base == "" || *bodiesPath == "" || *clients < 1 || *seconds <= 0 {
		fmt.Fprintln(os.Stderr, "eventkg-loadgen: -url and -bodies are required, -clients >= 1, -seconds > 0")
		os.Exit(2)
	}
	bodies, err := readBodies(*bodiesPath)
	if err != nil {
		fmt.Fprintln(os.Stderr, "eventkg-loadgen:", err)
		os.Exit(2)
	}
	target := *base + *path

	cpuStart := cpuSeconds()
	started := time.Now()
	deadline := started.Add(time.Duration(*seconds * float64(time.Second)))
	var issued atomic.Int64
	workers := make([]*worker, *clients)
	var wg sync.WaitGroup
	for w := range workers {
		workers[w] = &worker{codes: map[string]int{}}
		wg.Add(1)
		go func(me *worker) {
			defer wg.Done()
			// One connection per client, as the Python generator has.
			client := &http.Client{Timeout: time.Duration(*timeout * float64(time.Second)),
				Transport: &http.Transport{MaxIdleConnsPerHost: 1, MaxConnsPerHost: 1, DisableCompression: true}}
			for time.Now().Before(deadline) {
				i := issued.Add(1) - 1
				if i >= *maxRequests {
					return
				}
				body := bodies[(int64(*offset)+i)%int64(len(bodies))]
				req, _ := http.NewRequest(http.MethodPost, target, bytes.NewReader(body))
				req.Header.Set("Content-Type", "application/json")
				if *apiKey != "" {
					req.Header.Set("X-API-Key", *apiKey)
				}
				t0 := time.Now()
				resp, err := client.Do(req)
				if err != nil {
					me.errors++
					me.failed = append(me.failed, float64(time.Since(t0).Microseconds())/1000)
					me.codes[errorName(err)]++
					continue
				}
				_, copyErr := io.Copy(io.Discard, resp.Body) // to the end, so the connection is reused
				resp.Body.Close()
				elapsed := float64(time.Since(t0).Microseconds()) / 1000
				if copyErr != nil {
					me.errors++
					me.failed = append(me.failed, elapsed)
					me.codes[errorName(copyErr)]++
					continue
				}
				me.codes[strconv.Itoa(resp.StatusCode)]++
				if resp.StatusCode >= 200 && resp.StatusCode < 300 {
					me.completed++
					me.latencies = append(me.latencies, elapsed)
				} else {
					me.errors++
					me.failed = append(me.failed, elapsed)
				}
				if wait := pause(resp); *retryAfter && wait > 0 {
					if left := time.Until(deadline); left < wait {
						wait = left
					}
					time.Sleep(wait)
				}
			}
		}(workers[w])
	}
	wg.Wait()
	out := result{Clients: *clients, Seconds: time.Since(started).Seconds(), Codes: map[string]int{},
		LatenciesMs: []float64{}, ErrorLatenciesMs: []float64{}}
	for _, w := range workers {
		out.Completed += w.completed
		out.Errors += w.errors
		out.LatenciesMs = append(out.LatenciesMs, w.latencies...)
		out.ErrorLatenciesMs = append(out.ErrorLatenciesMs, w.failed...)
		for code, n := range w.codes {
			out.Codes[code] += n
		}
	}
	out.CPUSeconds = cpuSeconds() - cpuStart
	if err := json.NewEncoder(os.Stdout).Encode(out); err != nil {
		fmt.Fprintln(os.Stderr, "eventkg-loadgen:", err)
		os.Exit(1)
	}
}

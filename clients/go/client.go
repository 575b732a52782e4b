// Package eventkg is a Go client of the VLN-EventKG knowledge service (kg_api) and planner:
// standard library HTTP, context-aware calls, typed errors, retry with backoff on 503 and on
// network errors.
//
//	kg := eventkg.NewKgAPI("http://127.0.0.1:8100", eventkg.WithAPIKey(key))
//	res, err := kg.Retrieve(ctx, eventkg.RetrieveRequest{Text: "pick up the apple", K: 5})
package eventkg

import (
	"bytes"
	"context"
	"encoding/json"
	"errors"
	"fmt"
	"io"
	"math/rand/v2"
	"net/http"
	"net/url"
	"strconv"
	"time"
)

const (
	DefaultKgAPIURL   = "http://127.0.0.1:8100"
	DefaultPlannerURL = "http://127.0.0.1:8300"
)

type options struct {
	apiKey     string
	timeout    time.Duration
	retries    int
	backoff    time.Duration
	maxBackoff time.Duration
	http       *http.Client
}

// Option configures a client.
type Option func(*options)

// WithAPIKey sends the key as X-API-Key (kg_api's EVENTKG_API_KEY).
func WithAPIKey(key string) Option { return func(o *options) { o.apiKey = key } }

// WithTimeout bounds each attempt (default 10 s); the context bounds the whole call.
func WithTimeout(d time.Duration) Option { return func(o *options) { o.timeout = d } }

// WithRetries sets the attempts after the first on 503, network errors and timeouts (default 3).
func WithRetries(n int) Option { return func(o *options) { o.retries = n } }

// WithBackoff sets the first wait (doubled per attempt, with jitter) and the cap of every wait,
// the server's Retry-After included (defaults 250 ms and 5 s).
func WithBackoff(first, max time.Duration) Option {
	return func(o *options) { o.backoff, o.maxBackoff = first, max }
}

// WithHTTPClient uses the given http.Client (its Timeout should be unset: WithTimeout applies).
func WithHTTPClient(c *http.Client) Option { return func(o *options) { o.http = c } }

type transport struct {
	base string
	opts options
}

func newTransport(base string, opts []Option) transport {
	o := options{timeout: 10 * time.Second, retries: 3, backoff: 250 * time.Millisecond,
		maxBackoff: 5 * time.Second, http: &http.Client{}}
	for _, f := range opts {
		f(&o)
	}
	return transport{base: base, opts: o}
}

func (t transport) delay(attempt int, retryAfter int) time.Duration {
	if retryAfter > 0 {
		return min(time.Duration(retryAfter)*time.Second, t.opts.maxBackoff)
	}
	d := min(t.opts.backoff<<attempt, t.opts.maxBackoff)
	return time.Duration(float64(d) * (0.5 + rand.Float64()/2))
}

// do sends the request, retrying 503 answers and transport failures; ok lists the statuses whose
// body decodes into out (any other becomes an *Error).
func (t transport) do(ctx context.Context, method, path string, query url.Values, in, out any, ok ...int) error {
	if len(ok) == 0 {
		ok = []int{http.StatusOK}
	}
	op := method + " " + path
	var payload []byte
	if in != nil {
		var err error
		if payload, err = json.Marshal(in); err != nil {
			return fmt.Errorf("%s: encoding the request: %w", op, err)
		}
	}
	target := t.base + path
	if len(query) > 0 {
		target += "?" + query.Encode()
	}
	for attempt := 0; ; attempt++ {
		status, body, retryAfter, err := t.once(ctx, method, target, payload)
		last := attempt >= t.opts.retries
		switch {
		case err != nil && ctx.Err() != nil:
			return &Error{Op: op, Message: ctx.Err().Error(), Err: ctx.Err()}
		case err != nil && last:
			return &Error{Op: op, Message: fmt.Sprintf("no answer after %d attempts: %v", attempt+1, err), Err: err}
		case err != nil:
		case contains(ok, status):
			if err := json.Unmarshal(body, out); err != nil {
				return fmt.Errorf("%s: decoding the answer: %w", op, err)
			}
			return nil
		case status != http.StatusServiceUnavailable || last:
			e := parseError(status, body, op)
			e.RetryAfter = retryAfter
			return e
		}
		select {
		case <-time.After(t.delay(attempt, retryAfter)):
		case <-ctx.Done():
			return &Error{Op: op, Message: ctx.Err().Error(), Err: ctx.Err()}
		}
	}
}

func (t transport) once(ctx context.Context, method, target string, payload []byte) (int, []byte, int, error) {
	ctx, cancel := context.WithTimeout(ctx, t.opts.timeout)
	defer cancel()
	var reader io.Reader
	if payload != nil {
		reader = bytes.NewReader(payload)
	}
	req, err := http.NewRequestWithContext(ctx, method, target, reader)
	if err != nil {
		return 0, nil, 0, err
	}
	req.Header.Set("Accept", "application/json")
	if payload != nil {
		req.Header.Set("Content-Type", "application/json")
	}
	if t.opts.apiKey != "" {
		req.Header.Set("X-API-Key", t.opts.apiKey)
	}
	resp, err := t.opts.http.Do(req)
	if err != nil {
		if errors.Is(err, context.DeadlineExceeded) && ctx.Err() != nil {
			err = fmt.Errorf("no answer within %s: %w", t.opts.timeout, err)
		}
		return 0, nil, 0, err
	}
	defer resp.Body.Close()
	body, err := io.ReadAll(resp.Body)
	if err != nil {
		return 0, nil, 0, err
	}
	retryAfter, _ := strconv.Atoi(resp.Header.Get("Retry-After"))
	return resp.StatusCode, body, retryAfter, nil
}

func contains(list []int, v int) bool {
	for _, x := range list {
		if x == v {
			return true
		}
	}
	return false
}

// KgAPI is a client of the knowledge service.
type KgAPI struct{ t transport }

// NewKgAPI returns a client of the kg_api at baseURL (e.g. DefaultKgAPIURL).
func NewKgAPI(baseURL string, opts ...Option) *KgAPI { return &KgAPI{newTransport(baseURL, opts)} }

// Retrieve returns the K events most similar to the subtask just done, each with its successors.
func (c *KgAPI) Retrieve(ctx context.Context, req RetrieveRequest) (*RetrieveResponse, error) {
	var out RetrieveResponse
	return &out, c.t.do(ctx, http.MethodPost, "/v1/retrieve", nil, req, &out)
}

// RetrieveBatch runs many retrievals in one request; results come in the queries' order.
func (c *KgAPI) RetrieveBatch(ctx context.Context, queries []RetrieveRequest) (*BatchRetrieveResponse, error) {
	var out BatchRetrieveResponse
	return &out, c.t.do(ctx, http.MethodPost, "/v1/retrieve/batch", nil, BatchRetrieveRequest{queries}, &out)
}

// RetrieveStart returns, at the start of a task, the most similar tasks and their first subtasks.
func (c *KgAPI) RetrieveStart(ctx context.Context, req StartRequest) (*StartResponse, error) {
	var out StartResponse
	return &out, c.t.do(ctx, http.MethodPost, "/v1/retrieve/start", nil, req, &out)
}

func limitQuery(limit int) url.Values {
	q := url.Values{}
	if limit > 0 {
		q.Set("limit", strconv.Itoa(limit))
	}
	return q
}

// Event returns one event with its successors and predecessors (limit 0: the service's default).
func (c *KgAPI) Event(ctx context.Context, uid string, limit int) (*EventResponse, error) {
	var out EventResponse
	return &out, c.t.do(ctx, http.MethodGet, "/v1/events/"+url.PathEscape(uid), limitQuery(limit), nil, &out)
}

// Task returns one task with its ordered subtasks.
func (c *KgAPI) Task(ctx context.Context, uid string) (*TaskResponse, error) {
	var out TaskResponse
	return &out, c.t.do(ctx, http.MethodGet, "/v1/tasks/"+url.PathEscape(uid), nil, nil, &out)
}

// ConceptNext returns the conceptualised successor distribution of a concept (key + dataset).
func (c *KgAPI) ConceptNext(ctx context.Context, key string, dataset Dataset, limit int) (*ConceptNextResponse, error) {
	var out ConceptNextResponse
	q := limitQuery(limit)
	q.Set("dataset", string(dataset))
	return &out, c.t.do(ctx, http.MethodGet, "/v1/concepts/"+url.PathEscape(key)+"/next", q, nil, &out)
}

// ConceptEnds returns what a concept looks like when it is done: where its steps end and how long they last.
func (c *KgAPI) ConceptEnds(ctx context.Context, key string, dataset Dataset) (*ConceptEndsResponse, error) {
	var out ConceptEndsResponse
	q := url.Values{}
	q.Set("dataset", string(dataset))
	return &out, c.t.do(ctx, http.MethodGet, "/v1/concepts/"+url.PathEscape(key)+"/ends", q, nil, &out)
}

// Stats returns node and relationship counts, the embedding model and per-dataset D_avg.
func (c *KgAPI) Stats(ctx context.Context) (*StatsResponse, error) {
	var out StatsResponse
	return &out, c.t.do(ctx, http.MethodGet, "/v1/stats", nil, nil, &out)
}

// Ready returns the readiness; not ready (503) is an answer, not an error, and is not retried.
func (c *KgAPI) Ready(ctx context.Context) (*Readiness, error) {
	return ready(ctx, c.t)
}

func ready(ctx context.Context, t transport) (*Readiness, error) {
	var out Readiness
	t.opts.retries = 0
	return &out, t.do(ctx, http.MethodGet, "/readyz", nil, nil, &out, http.StatusOK, http.StatusServiceUnavailable)
}

// Planner is a client of the planner service.
type Planner struct{ t transport }

// NewPlanner returns a client of the planner at baseURL (e.g. DefaultPlannerURL).
func NewPlanner(baseURL string, opts ...Option) *Planner {
	return &Planner{newTransport(baseURL, opts)}
}

// PlanNext returns the next subtask of the task after its history (Done when there is none).
func (c *Planner) PlanNext(ctx context.Context, req PlanRequest) (*PlanResponse, error) {
	var out PlanResponse
	return &out, c.t.do(ctx, http.MethodPost, "/v1/plan/next", nil, req, &out)
}

// Replan returns a subtask other than the failed one (and the earlier failures).
func (c *Planner) Replan(ctx context.Context, req ReplanRequest) (*PlanResponse, error) {
	var out PlanResponse
	return &out, c.t.do(ctx, http.MethodPost, "/v1/plan/replan", nil, req, &out)
}

// Ready returns the planner's readiness (ready when its knowledge service answers).
func (c *Planner) Ready(ctx context.Context) (*Readiness, error) { return ready(ctx, c.t) }

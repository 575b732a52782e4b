package eventkg

import (
	"encoding/json"
	"errors"
	"fmt"
	"strings"
)

// Sentinels for errors.Is: every *Error wraps the one of its status.
var (
	ErrBadInput     = errors.New("bad input")     // 422
	ErrNotFound     = errors.New("not found")     // 404
	ErrUnauthorized = errors.New("unauthorized")  // 401
	ErrUnavailable  = errors.New("unavailable")   // 503 after the retries, unreachable, or timed out
	ErrService      = errors.New("service error") // any other status
)

// Error is an error answer of kg_api or the planner (or no answer at all: Status 0).
type Error struct {
	Status     int          // HTTP status; 0 when no answer came
	Code       string       // error.code of the envelope, e.g. "bad_input", "not_found"
	Message    string       // error.message, or FastAPI's detail
	Fields     []FieldError // for 422: each offending field
	RetryAfter int          // for 503: the Retry-After seconds the service sent
	Op         string       // "POST /v1/retrieve"
	Err        error        // the underlying transport error, when there was no answer
}

func (e *Error) Error() string {
	if e.Status == 0 {
		return fmt.Sprintf("%s: %s", e.Op, e.Message)
	}
	return fmt.Sprintf("%s: HTTP %d %s: %s", e.Op, e.Status, e.Code, e.Message)
}

func (e *Error) Unwrap() []error {
	kind := ErrService
	switch e.Status {
	case 0, 503:
		kind = ErrUnavailable
	case 422:
		kind = ErrBadInput
	case 404:
		kind = ErrNotFound
	case 401:
		kind = ErrUnauthorized
	}
	if e.Err != nil {
		return []error{kind, e.Err}
	}
	return []error{kind}
}

// parseError reads either envelope: {"error": {code, message, fields}} or FastAPI's
// {"detail": "..." | [{loc, msg, type}, ...]}.
func parseError(status int, body []byte, op string) *Error {
	e := &Error{Status: status, Op: op}
	var envelope struct {
		Error  *ErrorDetail    `json:"error"`
		Detail json.RawMessage `json:"detail"`
	}
	if json.Unmarshal(body, &envelope) == nil {
		switch {
		case envelope.Error != nil:
			e.Code, e.Message, e.Fields = envelope.Error.Code, envelope.Error.Message, envelope.Error.Fields
		case len(envelope.Detail) > 0:
			var text string
			if json.Unmarshal(envelope.Detail, &text) == nil {
				e.Message = text
			} else if json.Unmarshal(envelope.Detail, &e.Fields) == nil {
				names := make([]string, len(e.Fields))
				for i, f := range e.Fields {
					names[i] = f.Path()
				}
				e.Message = "invalid request: " + strings.Join(names, ", ")
			}
		}
	}
	if e.Message == "" {
		e.Message = strings.TrimSpace(string(body))
	}
	return e
}

// Path is the field's location joined with dots, e.g. "body.k".
func (f FieldError) Path() string {
	parts := make([]string, len(f.Loc))
	for i, p := range f.Loc {
		parts[i] = fmt.Sprint(p)
	}
	return strings.Join(parts, ".")
}
